"""sim_node: plays a drive live on the contract topics with exact sample stamps (issue 4).

The stamps are the drive's own ``t0 + k/fs`` shifted to the playback's start, never ``now()`` at
publish time. Modes:

* ``realtime``: stamps start at the wall clock; a message is published when the wall clock reaches
  its stamp (scaled by ``rate``), in batches every ``batch_period_s`` (<= 10 ms).
* ``fast``: stamps keep the drive's own ``t0``; ``/clock`` is published with the stamp of the newest
  message so ``use_sim_time`` nodes follow; paced at ``rate`` x real time (0 = unpaced; best-effort
  subscribers lose samples when they cannot keep up, so pace it).

``lossless`` (default false: a vehicle's sensors do not wait for anyone): reliable + keep-all
publishers (:func:`vbi_ros.ros.qos.lossless_qos`). A subscriber that also asks for it (detector_node
``lossless``, ``vbi-ros record``) then never loses a sample: when it lags, its full history stops
acknowledging, ``publish`` blocks and sim_node waits for it (counted as ``waits`` / ``waited_s`` in the
stats); at the end it waits (``ack_timeout_s``) until every message is acknowledged before exiting. In fast mode the playback then re-bases its schedule instead of bursting to catch up, so the
pace is ``rate`` or whatever the slowest lossless subscriber sustains. Best-effort subscribers still
match (and may drop).

Usage: ``sim_node --ros-args -p scenario:=route.yaml -p mode:=fast -p rate:=10.0``
(or ``-p bag:=drive.mcap`` to replay a recorded drive).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbi_ros.ros.env import ensure_ament_prefix

ensure_ament_prefix()

import rclpy  # noqa: E402
from rcl_interfaces.msg import ParameterDescriptor, ParameterType  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from vbi_ros.errors import UserError  # noqa: E402
from vbi_ros.ros import qos  # noqa: E402
from vbi_ros.ros.runtime import shutdown, spin_in_thread  # noqa: E402
from vbi_ros.ros.topics import CLOCK_TOPIC, TRUTH, by_bag_name, msg_class  # noqa: E402

from .playlist import Playlist, restamp  # noqa: E402
from .source import Overrides, load_source  # noqa: E402

# Publisher (writer) history: deeper than the subscribers' queues, so that a catch-up burst after the
# process was starved of CPU never overwrites samples the middleware has not sent yet.
_DEPTHS = {"imu": 5 * qos.IMU_DEPTH, "odom": 5 * qos.ODOM_DEPTH, "truth": 5 * qos.ODOM_DEPTH,
           "gps": 5 * qos.GPS_DEPTH}
MAX_BURST = 300   # messages published back to back before yielding to the middleware threads
REBASE_BEHIND_S = 0.2   # lossless fast mode: this far behind the schedule (a subscriber made us wait), re-base it


@dataclass
class DelayStats:
    """Stamp-to-publish delays (s) of published messages, bounded memory."""

    cap: int = 200_000
    delays_s: list[np.ndarray] = field(default_factory=list)
    n: int = 0

    def add(self, d: np.ndarray) -> None:
        if self.n < self.cap:
            self.delays_s.append(d)
            self.n += d.size

    def summary(self) -> dict[str, float]:
        if not self.delays_s:
            return {"n": 0}
        d = np.concatenate(self.delays_s)
        return {"n": int(d.size), "p50_s": float(np.percentile(d, 50)), "p99_s": float(np.percentile(d, 99)),
                "max_s": float(d.max())}


def _desc(text: str, ptype: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, type=ptype)


class SimNode(Node):
    """Publishes a :class:`Playlist` on the contract topics."""

    def __init__(self, playlist: Playlist | None = None, **kwargs) -> None:
        super().__init__("sim_node", **kwargs)
        P = ParameterType
        self.declare_parameter("scenario", "", _desc("scenario YAML to simulate and play", P.PARAMETER_STRING))
        self.declare_parameter("bag", "", _desc("drive bag (rosbag2 MCAP) to play instead of a scenario",
                                                P.PARAMETER_STRING))
        self.declare_parameter("save_bag", "", _desc("also write the simulated drive bag here", P.PARAMETER_STRING))
        self.declare_parameter("mode", "realtime", _desc("realtime (stamps follow the wall clock) or fast "
                                                         "(publishes /clock)", P.PARAMETER_STRING))
        self.declare_parameter("rate", 1.0, _desc("rate factor: simulated seconds per wall second "
                                                  "(fast mode: 0 = unpaced)", P.PARAMETER_DOUBLE))
        self.declare_parameter("repeat", 1, _desc("number of passes of the drive (0 = forever)", P.PARAMETER_INTEGER))
        self.declare_parameter("gap_s", 1.0, _desc("stamp gap between repeated passes, s", P.PARAMETER_DOUBLE))
        self.declare_parameter("batch_period_s", 0.005, _desc("publishing batch period, s (<= 0.01)",
                                                              P.PARAMETER_DOUBLE))
        self.declare_parameter("noise_pct", math.nan, _desc("override: IMU noise, paper's rule X %",
                                                            P.PARAMETER_DOUBLE))
        self.declare_parameter("noise_sigma_mps2", math.nan, _desc("override: IMU noise sigma, m/s^2",
                                                                   P.PARAMETER_DOUBLE))
        self.declare_parameter("gps_offset_m", math.nan, _desc("override: GPS along-road offset, m",
                                                               P.PARAMETER_DOUBLE))
        self.declare_parameter("gps_sigma_m", math.nan, _desc("override: GPS white noise sigma, m",
                                                              P.PARAMETER_DOUBLE))
        self.declare_parameter("seed", -1, _desc("override: random seed (-1 = scenario's)", P.PARAMETER_INTEGER))
        self.declare_parameter("lossless", False, _desc("reliable + keep-all publishers: wait for lagging "
                                                        "lossless subscribers instead of dropping", P.PARAMETER_BOOL))
        self.declare_parameter("ack_timeout_s", 120.0, _desc("lossless: at the end wait this long for the "
                                                             "subscribers to acknowledge every message, s",
                                                             P.PARAMETER_DOUBLE))
        self.declare_parameter("publish_truth", True, _desc("publish ground_truth/odom", P.PARAMETER_BOOL))
        self.declare_parameter("wait_for_subscribers", 0, _desc("wait until the front IMU topic has this many "
                                                                "subscribers before playing", P.PARAMETER_INTEGER))
        self.declare_parameter("wait_timeout_s", 20.0, _desc("give up waiting for subscribers after, s",
                                                             P.PARAMETER_DOUBLE))
        self.declare_parameter("settle_s", 1.0, _desc("after the subscribers appear, wait this long for all "
                                                      "their endpoints to match, s", P.PARAMETER_DOUBLE))
        self.declare_parameter("linger_s", 0.5, _desc("stay alive after the last message, s", P.PARAMETER_DOUBLE))
        self.declare_parameter("stats_file", "", _desc("write playback statistics (JSON) here at exit",
                                                       P.PARAMETER_STRING))

        g = lambda name: self.get_parameter(name).value  # noqa: E731
        self.mode = str(g("mode"))
        if self.mode not in ("realtime", "fast"):
            raise UserError(f"sim_node parameter mode must be 'realtime' or 'fast', got {self.mode!r}")
        self.rate = float(g("rate"))
        if not (self.rate > 0 or (self.mode == "fast" and self.rate == 0)):
            raise UserError(f"sim_node parameter rate must be > 0 (0 only in fast mode), got {self.rate}")
        self.repeat = int(g("repeat"))
        if self.repeat < 0:
            raise UserError(f"sim_node parameter repeat must be >= 0, got {self.repeat}")
        self.gap_ns = int(round(float(g("gap_s")) * 1e9))
        self.batch_period_s = min(max(float(g("batch_period_s")), 0.0005), 0.01)
        self.stats_file = str(g("stats_file"))
        if playlist is None:
            overrides = Overrides(float(g("noise_pct")), float(g("noise_sigma_mps2")), float(g("gps_offset_m")),
                                  float(g("gps_sigma_m")), int(g("seed")))
            t = time.monotonic()
            playlist = load_source(str(g("scenario")), str(g("bag")), overrides, str(g("save_bag")))
            self.get_logger().info(f"drive ready: {len(playlist)} messages, {playlist.duration_ns / 1e9:.2f} s "
                                   f"(prepared in {time.monotonic() - t:.2f} s)")
        self.playlist = playlist
        self.publish_truth = bool(g("publish_truth"))
        self.lossless = bool(g("lossless"))
        self.ack_timeout_s = float(g("ack_timeout_s"))
        self.waits = 0              # publish calls that timed out on a full lossless subscriber (retried)
        self.waited_s = 0.0
        self.rebases = 0
        self.wait_for_subscribers = int(g("wait_for_subscribers"))
        self.wait_timeout_s = float(g("wait_timeout_s"))
        self.linger_s = float(g("linger_s"))
        self.settle_s = float(g("settle_s"))

        self._pubs = []
        for track in playlist.tracks:
            try:
                spec = by_bag_name(track.topic)
            except KeyError:
                self._pubs.append(None)
                self.get_logger().warn(f"not publishing non-contract topic {track.topic}")
                continue
            if spec is TRUTH and not self.publish_truth:
                self._pubs.append(None)
                continue
            profile = qos.lossless_qos() if self.lossless else qos.sensor_qos(_DEPTHS[spec.kind])
            self._pubs.append(self.create_publisher(msg_class(spec.type_name), spec.name, profile))
        self._front = next((p for p, t in zip(self._pubs, playlist.tracks) if t.topic.endswith("front_axle/imu")),
                           None)
        self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, qos.clock_qos()) if self.mode == "fast" else None
        self.delays = DelayStats()
        self.published = 0
        self.passes_done = 0
        self._first_pub_wall: float | None = None
        self._cpu0 = time.process_time()
        self._last_pub_wall = 0.0

    # -- playback -----------------------------------------------------------------------------------
    def wait_for_peers(self) -> bool:
        if self.wait_for_subscribers <= 0 or self._front is None:
            return True
        deadline = time.monotonic() + self.wait_timeout_s
        while rclpy.ok() and time.monotonic() < deadline:
            if self._front.get_subscription_count() >= self.wait_for_subscribers:
                time.sleep(self.settle_s)  # let the remaining endpoints of the subscriber(s) match too
                return True
            time.sleep(0.05)
        self.get_logger().warn(f"only {self._front.get_subscription_count()} subscriber(s) after "
                               f"{self.wait_timeout_s:.0f} s; playing anyway")
        return False

    def play(self) -> None:
        """Play all passes; returns when done or when the context shuts down."""
        pl = self.playlist
        rel = pl.order_stamp_ns - pl.t_first_ns
        if self.mode == "realtime":
            t0 = (time.time_ns() // 1_000_000 + 200) * 1_000_000   # whole ms, a little ahead
        else:
            t0 = pl.t_first_ns
        rep = 0
        self._cpu0 = time.process_time()
        while rclpy.ok() and (self.repeat == 0 or rep < self.repeat):
            self._play_pass(t0, rel)
            if not rclpy.ok():
                break
            rep += 1
            self.passes_done = rep
            t0 = t0 + pl.duration_ns + self.gap_ns
            self.get_logger().info(f"pass {rep} done ({self.published} messages published)")
            if self.mode == "realtime":
                t0 = max(t0, (time.time_ns() // 1_000_000) * 1_000_000)

    def _play_pass(self, t0_ns: int, rel_ns: np.ndarray) -> None:
        n = rel_ns.size
        if self.mode == "realtime":
            wall0 = t0_ns / 1e9     # wall time (s, epoch) of rel = 0
            now = time.time
        else:
            wall0 = time.monotonic()
            now = time.monotonic
        rate = self.rate
        i = 0
        while i < n and rclpy.ok():
            t = now()
            if rate > 0:
                due_rel_ns = int((t - wall0) * rate * 1e9)
                stop = min(int(np.searchsorted(rel_ns, due_rel_ns, side="right")), i + MAX_BURST)
                if stop <= i:
                    next_wall = wall0 + rel_ns[i] / 1e9 / rate
                    time.sleep(min(max(next_wall - t, 0.0), self.batch_period_s))
                    continue
            else:
                stop = min(n, i + 200)
            self._publish_range(i, stop, t0_ns)
            self._last_pub_wall = time.monotonic()
            if self._first_pub_wall is None:
                self._first_pub_wall = self._last_pub_wall
            if rate > 0:
                due = wall0 + rel_ns[i:stop] / 1e9 / rate
                self.delays.add(now() - due)
            behind = rate > 0 and stop < n and rel_ns[stop] <= due_rel_ns
            i = stop
            if behind and self.lossless and self.mode == "fast" and i < n:
                lag_s = (now() - wall0) - rel_ns[i] / 1e9 / rate
                if lag_s > REBASE_BEHIND_S:     # a lossless subscriber held us back: keep its pace, no burst
                    wall0 += lag_s
                    self.rebases += 1
                    behind = False
            if behind:
                time.sleep(0.0005)     # catching up: yield briefly, then the next burst
            elif rate > 0 and i < n:
                time.sleep(self.batch_period_s)

    def _publish_range(self, start: int, stop: int, t0_ns: int) -> None:
        pl = self.playlist
        first = pl.t_first_ns
        last_stamp = None
        # keep the global time order across topics inside the batch
        for k in range(start, stop):
            ti = int(pl.order_track[k])
            pub = self._pubs[ti]
            if pub is None:
                continue
            track = pl.tracks[ti]
            idx = int(pl.order_index[k])
            stamp = t0_ns + int(track.stamp_ns[idx]) - first
            self._publish(pub, restamp(track.payloads[idx], stamp))
            last_stamp = stamp
            self.published += 1
        if self._clock_pub is not None and last_stamp is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(last_stamp, 1_000_000_000)
            self._clock_pub.publish(msg)

    def wait_for_acks(self) -> bool:
        """Lossless: block until every subscriber has every message (a process that exits with
        unacknowledged samples in its writer history loses them)."""
        if not self.lossless:
            return True
        from rclpy.duration import Duration
        deadline = time.monotonic() + self.ack_timeout_s
        for pub in [p for p in self._pubs if p is not None]:
            left = max(deadline - time.monotonic(), 0.0)
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warn(f"{pub.topic_name}: not every message acknowledged after "
                                       f"{self.ack_timeout_s:g} s")
                return False
        return True

    def _publish(self, pub, data: bytes) -> None:
        """Publish; in lossless mode a publish that timed out on a full subscriber is retried until
        it goes through (or the node shuts down): the subscriber sets the pace."""
        if not self.lossless:
            pub.publish(data)
            return
        while True:
            t = time.monotonic()
            try:
                pub.publish(data)
                return
            except _rclpy.RCLError:
                self.waits += 1
                self.waited_s += time.monotonic() - t
                if not rclpy.ok():
                    return
                if self.waits == 1:
                    self.get_logger().info("a lossless subscriber lags: waiting for it (publish retried)")

    def write_stats(self) -> dict:
        sim_s = (self.passes_done * self.playlist.duration_ns + max(self.passes_done - 1, 0) * self.gap_ns) / 1e9
        wall_s = (self._last_pub_wall - self._first_pub_wall) if self._first_pub_wall is not None else 0.0
        stats = {"mode": self.mode, "rate": self.rate, "published": self.published, "passes": self.passes_done,
                 "wall_s": wall_s, "sim_s": sim_s, "play_cpu_s": time.process_time() - self._cpu0, "real_time_factor": sim_s / wall_s if wall_s > 0 else math.nan,
                 "stamp_to_publish_delay": self.delays.summary(), "lossless": self.lossless,
                 "waits": self.waits, "waited_s": round(self.waited_s, 3), "rebases": self.rebases}
        if self.stats_file:
            Path(self.stats_file).write_text(json.dumps(stats, indent=1))
        return stats


def main(args: list[str] | None = None) -> int:
    from vbi_ros._numba_startup import lean_numba
    from vbi_ros._scipy_startup import skip_docstring_notes
    skip_docstring_notes()      # SciPy's import-time docstring rewrite (vbi_ros/_scipy_startup.py)
    lean_numba()                # numba without its cffi/BLAS probes (vbi_ros/_numba_startup.py)
    rclpy.init(args=args)
    node = None
    executor = None
    spinner = None
    code = 0
    try:
        node = SimNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = spin_in_thread(executor)
        node.wait_for_peers()
        node.play()
        node.wait_for_acks()
        stats = node.write_stats()
        if rclpy.ok():
            node.get_logger().info(f"done: {json.dumps(stats)}")
        end = time.monotonic() + node.linger_s
        while rclpy.ok() and time.monotonic() < end:
            time.sleep(0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except UserError as exc:
        print(f"sim_node: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        shutdown(executor, spinner, [node])
    return code


if __name__ == "__main__":
    sys.exit(main())
