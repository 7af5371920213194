"""Output files of every command: checked first, written atomically, never half-written.

``check_output_path(path)`` refuses (one-line :class:`UserError`, exit 2) a missing directory
(never created silently), a directory as the target, or a place that cannot be written.
``atomic_output(path)`` is a context manager giving a file object on a temporary file in the
target's directory; only when the block finishes without error is the file fsynced and renamed
over ``path`` (``os.replace``, the directory fsynced), so an existing output survives a failed
run untouched and a failure leaves no file at all. ``atomic_write_bytes`` does the same for bytes.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from vbi_ros.errors import UserError


def check_output_path(path: str | os.PathLike, what: str = "output", *, allow_dir: bool = False
                      ) -> Path:
    """``path`` as a Path if a file can be created or replaced there, else a UserError
    (``allow_dir``: the target may be an existing directory, e.g. a bag being replaced)."""
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise UserError(f"{what} {str(path)!r}: not a file name")
    if p.is_dir() and not allow_dir:
        raise UserError(f"{what} {p}: is a directory (give a file name)")
    parent = p.parent
    if not parent.exists():
        raise UserError(f"{what} {p}: directory {parent} does not exist (create it first)")
    if not parent.is_dir():
        raise UserError(f"{what} {p}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{what} {p}: cannot write in {parent} (permission denied)")
    try:   # the real test (root passes os.access everywhere; /proc, read-only mounts, full disks)
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
    except OSError as exc:
        raise UserError(f"{what} {p}: cannot write in {parent} ({exc.strerror or exc})") from None
    os.close(fd)
    _unlink(probe)
    return p


def fsync_dir(directory: str | os.PathLike) -> None:
    """fsync a directory (so a rename in it is durable); silently skipped where unsupported."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "w", *, encoding: str | None = "utf-8",
                  what: str = "output", check: bool = True, durable: bool = True) -> Iterator[IO]:
    """Write ``path`` through a temporary file renamed into place when the block succeeds.
    ``durable=False``: no fsync of the file and its directory (still all-or-nothing for a killed
    process; for a file whose loss in a power cut is detected by a durable record of its hash)."""
    p = check_output_path(path, what) if check else Path(path)
    binary = "b" in mode
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise UserError(f"{what} {p}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, mode, encoding=None if binary else encoding) as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, p)
    except OSError as exc:
        _unlink(tmp)
        raise UserError(f"{what} {p}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        _unlink(tmp)
        raise
    if durable:
        fsync_dir(p.parent)


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def atomic_write_bytes(path: str | os.PathLike, data: bytes, what: str = "output", durable: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + fsync + rename + directory fsync;
    ``durable=False``: without the two fsyncs, see :func:`atomic_output`).
    The directory must exist (the caller creates its own output directories)."""
    with atomic_output(path, "wb", what=what, check=False, durable=durable) as fh:
        fh.write(data)
