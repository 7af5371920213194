"""QoS profiles of the live system.

Sensor streams are best effort (REP-2003 sensor data) but with queues deep enough for bursts at
1 kHz: a depth of 5 loses samples whenever the executor is late by 5 ms. Playback and tests may
choose :func:`lossless_qos` instead (sim_node / detector_node parameter ``lossless``): reliable +
keep all on both sides, so a starved subscriber makes the publisher wait instead of losing samples.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

IMU_DEPTH = 1000    # 1 s at 1 kHz
ODOM_DEPTH = 200    # 2 s at 100 Hz
GPS_DEPTH = 50      # 5 s at 10 Hz
EVENTS_DEPTH = 100


def sensor_qos(depth: int) -> QoSProfile:
    """Best effort, volatile, keep last ``depth``."""
    if depth < 1:
        raise ValueError(f"queue depth must be >= 1, got {depth}")
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


def lossless_qos() -> QoSProfile:
    """Reliable, volatile, keep all: nothing is dropped; when the subscriber's history is full
    (Fast DDS's default resource limit, 5000 samples) it stops acknowledging and the publisher's
    ``publish`` blocks (then fails after the writer's max_blocking_time, 100 ms: the caller retries).
    Both sides must use it: a best-effort or keep-last reader still drops."""
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def events_qos(depth: int = EVENTS_DEPTH) -> QoSProfile:
    """Reliable + transient local: a subscriber joining late still gets the last ``depth`` events."""
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Default reliable, volatile (diagnostics)."""
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def clock_qos() -> QoSProfile:
    """/clock as rclpy's time source subscribes to it (reliable, depth 1 is enough)."""
    return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
