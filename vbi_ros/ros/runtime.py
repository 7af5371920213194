"""Process plumbing shared by the nodes: background spinning and an orderly shutdown.

Only rclpy API common to Jazzy (7.1) and newer: ``rclpy.init(args=...)``, executors, and
``try_shutdown``. Shutting the context down first wakes a spinning executor (it raises
``ExternalShutdownException``, which is the normal way out), then the thread is joined and the
nodes destroyed — in that order, or the interpreter aborts at exit.
"""
from __future__ import annotations

import threading

import rclpy
from rclpy.executors import ExternalShutdownException


def spin_in_thread(executor) -> threading.Thread:
    def _spin() -> None:
        try:
            executor.spin()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass
        except Exception as exc:  # an exception in a callback: report it, keep the process orderly
            if rclpy.ok():
                import traceback
                traceback.print_exc()
                _try_shutdown()
            else:
                del exc

    thread = threading.Thread(target=_spin, name="rclpy-spin", daemon=True)
    thread.start()
    return thread


def shutdown(executor=None, thread: threading.Thread | None = None, nodes=()) -> None:
    """Stop everything this process started, in the order rclpy needs."""
    _try_shutdown()
    if thread is not None:
        thread.join(timeout=2.0)
    if executor is not None:
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
    for node in nodes:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass


def _try_shutdown() -> None:
    """``rclpy.try_shutdown`` that tolerates rclpy's own SIGINT handler shutting the context down
    at the same moment (``RCLError: rcl_shutdown already called``)."""
    try:
        rclpy.try_shutdown()
    except Exception:
        if rclpy.ok():
            raise
