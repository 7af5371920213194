"""Helpers for the live ROS 2 tests: an isolated domain per test, in-process spinning, sim_node runs."""
from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DRIVES = Path(os.environ.get("VBI_SHARED_DIR", REPO.parent / "shared")) / "reference-data" / "drives"
REF_DRIVE = DRIVES / "smooth_ref_v10_X1"


def ros_available() -> bool:
    try:
        os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
        import rclpy  # noqa: F401
        return True
    except ImportError:
        return False


class RosSession:
    """One rclpy context on a leased domain; nodes spun in a background thread."""

    def __init__(self, domain_id: int, env: dict[str, str]) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.domain_id = domain_id
        self.env = env
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self._thread = None

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        def run():
            try:
                self.executor.spin()
            except ExternalShutdownException:
                pass
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.context.try_shutdown()
        if self._thread is not None:
            self._thread.join(timeout=3)
        self.executor.shutdown(timeout_sec=1)
        for n in self.nodes:
            n.destroy_node()


@pytest.fixture
def ros_session(monkeypatch):
    if not ros_available():
        pytest.skip("rclpy not installed")
    from vbi_ros.ros.env import isolated_env, lease_domain_id

    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", "AMENT_PREFIX_PATH"):
        monkeypatch.setenv(k, env[k])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    session = RosSession(lease.domain_id, env)
    try:
        yield session
    finally:
        session.close()
        lease.release()


def wait_until(pred, timeout_s: float, period_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())
