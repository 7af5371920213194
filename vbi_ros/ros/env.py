"""An isolated ROS 2 environment for one process tree: its own domain id, localhost discovery.

Fast DDS maps domain ``d`` to UDP ports ``7400 + 250 d + ...``; two runs on the same domain would
see each other's topics. :func:`lease_domain_id` picks a domain id in 1..101 (the range Fast DDS
accepts with the default port mapping) that no other run on this machine holds: an ``flock`` on
``/tmp/vbi_ros_domain_<d>.lock`` (held for the lease's lifetime) plus a check that the domain's
first participant unicast port is not bound by some other ROS process.
"""
from __future__ import annotations

import errno
import fcntl
import os
import socket
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from vbi_ros.errors import UserError

DOMAIN_MIN = 1
DOMAIN_MAX = 101


def _port_in_use(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("0.0.0.0", port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def domain_looks_busy(domain_id: int) -> bool:
    """True if the unicast metatraffic port of participant 0 or 1 on that domain is bound."""
    base = 7400 + 250 * domain_id
    return _port_in_use(base + 10) or _port_in_use(base + 12)


@dataclass
class DomainLease:
    """A domain id held by this process until :meth:`release` (or the process exits)."""

    domain_id: int
    _fd: int | None = None

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lease_domain_id(preferred: int | None = None) -> DomainLease:
    """Reserve a free domain id, starting the search at ``preferred`` (default: from the pid)."""
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    start = (preferred if preferred is not None else os.getpid()) % span
    lock_dir = Path(tempfile.gettempdir())
    for i in range(span):
        domain = DOMAIN_MIN + (start + i) % span
        fd = os.open(lock_dir / f"vbi_ros_domain_{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if domain_looks_busy(domain):
            os.close(fd)
            continue
        return DomainLease(domain, fd)
    raise UserError(f"no free ROS_DOMAIN_ID in {DOMAIN_MIN}..{DOMAIN_MAX} on this machine")


def isolated_env(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for child processes: the domain, localhost-only discovery, UDP transport only.

    UDPv4 only because ``kill -9`` leaves Fast DDS shared-memory segments behind; AMENT_PREFIX_PATH
    defaults to this interpreter's prefix (the pip wheels install their ament index there).
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"   # node logs reach their file as they happen
    return env


def ensure_ament_prefix() -> None:
    """Set AMENT_PREFIX_PATH for this process if unset (needed by rclpy's type support lookup)."""
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
