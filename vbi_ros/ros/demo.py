"""``vbi-ros demo``: sim_node and detector_node as two processes on an isolated ROS domain.

The launcher leases a free ROS_DOMAIN_ID (two demos at once get different ones), starts the
detector (references of the demo's bridges: ``bags/references`` of a checkout, or built once into a
cache), then sim_node playing the demo route; it listens to ``bridge_events`` and to the
simulation's ``ground_truth/odom`` itself, prints every event as it arrives with its error against
the truth (``x_true(stamp) - true chainage of that end``, as the shared drives define it) and ends
with one summary table. Exit 0 when every bridge end of the route was detected.
"""
from __future__ import annotations

import json
import math
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from vbi_ros.errors import UserError
from vbi_ros.ros import procs
from vbi_ros.ros.env import isolated_env, lease_domain_id
from vbi_ros.ros.sample import config_path, demo_references, demo_route


@dataclass
class TruthTrack:
    """The simulation's ground truth as it streams in: stamp -> true front-axle chainage."""

    stamps: list[np.ndarray] = field(default_factory=list)
    chainage: list[np.ndarray] = field(default_factory=list)

    def add(self, stamp_ns: np.ndarray, chainage_m: np.ndarray) -> None:
        self.stamps.append(stamp_ns)
        self.chainage.append(chainage_m)

    def at(self, stamp_ns: int) -> float:
        if not self.stamps:
            return math.nan
        t = np.concatenate(self.stamps)
        x = np.concatenate(self.chainage)
        if stamp_ns < t[0] or stamp_ns > t[-1]:
            return math.nan
        return float(np.interp(stamp_ns, t, x))


@dataclass
class Row:
    bridge_id: str
    end: str
    true_m: float
    estimated_m: float = math.nan
    score: float = math.nan
    method: str = ""
    latency_s: float = math.nan

    @property
    def error_m(self) -> float:
        return self.estimated_m - self.true_m


def _bridge_ends(scenario_path: Path) -> dict[tuple[str, str], float]:
    from vbi_ros.scenario import load_scenario

    s = load_scenario(scenario_path)
    ends = {}
    for b in s.bridges:
        ends[(b.bridge_id, "entry")] = float(b.start_chainage_m)
        ends[(b.bridge_id, "exit")] = float(b.start_chainage_m + b.span_m)
    return ends


class _Listener:
    """In-process rclpy node on the demo's domain: bridge_events + ground_truth/odom."""

    def __init__(self, domain_id: int, namespace: str, on_event, lossless: bool = False) -> None:
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from vbi_ros.ros import qos
        from vbi_ros.ros.msg_codec import decode_batch

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("vbi_demo", namespace=namespace, context=self.context)
        self.truth = TruthTrack()
        self._decode = decode_batch
        self._lock = threading.Lock()
        self.node.create_subscription(String, "bridge_events", lambda m: on_event(m.data), qos.events_qos())
        self.node.create_subscription(Odometry, "ground_truth/odom", self._on_truth,
                                      qos.lossless_qos() if lossless else qos.sensor_qos(qos.ODOM_DEPTH),
                                      raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        from vbi_ros.ros.runtime import spin_in_thread
        self.thread = spin_in_thread(self.executor)

    def _on_truth(self, raw: bytes) -> None:
        d = self._decode("truth", [raw])
        with self._lock:
            self.truth.add(d.stamp_ns, d.values["distance_m"])

    def truth_at(self, stamp_ns: int) -> float:
        with self._lock:
            return self.truth.at(stamp_ns)

    def close(self) -> None:
        self.context.try_shutdown()
        self.thread.join(timeout=2.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        self.node.destroy_node()


def run_demo(*, scenario: Path | None = None, references: list[str] | None = None, mode: str = "realtime",
             rate: float = 1.0, timeout_s: float = 55.0, namespace: str = "", keep_logs: bool = False,
             extra_sim_params: dict | None = None, lossless: bool = False, out: TextIO = sys.stdout) -> int:
    """Run the live demo; returns the exit code (0 = every bridge end detected). ``lossless``:
    sim_node, detector_node and the truth listener on reliable keep-all topics (sim_node waits
    for a lagging detector instead of the detector losing samples)."""
    t_start = time.monotonic()
    scenario = Path(scenario) if scenario else demo_route()
    if not scenario.is_file():
        raise UserError(f"--scenario {scenario}: no such file")
    ends = _bridge_ends(scenario)
    if not ends:
        raise UserError(f"{scenario}: the route has no bridges")
    refs = demo_references(references)
    rows = {k: Row(k[0], k[1], v) for k, v in ends.items()}
    extra: list[str] = []
    order: list[tuple] = []
    log_dir = Path(tempfile.mkdtemp(prefix="vbi_demo_"))

    lease = lease_domain_id()
    env = isolated_env(lease.domain_id)
    print(f"vbi-ros demo: ROS_DOMAIN_ID={lease.domain_id} (localhost only), route {scenario.name} "
          f"with {len(ends) // 2} bridge(s), references {', '.join(str(r) for r in refs)}", file=out, flush=True)
    ns_args = ["-r", f"__ns:={namespace}"] if namespace else []
    det = sim = listener = None
    lock = threading.Lock()

    def on_event(line: str) -> None:
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            return
        key = (ev.get("bridge_id"), ev.get("event"))
        x = listener.truth_at(int(ev["stamp_ns"])) if listener else math.nan
        with lock:
            row = rows.get(key)
            if row is None:
                row = rows[key] = Row(str(key[0]), str(key[1]), math.nan)
                extra.append(f"{key}")
            row.estimated_m, row.score, row.method = x, float(ev.get("score") or math.nan), str(ev.get("method", ""))
            order.append(key)
        print(f"[{time.monotonic() - t_start:5.1f} s] {row.bridge_id:>4} {row.end:<5} at stamp "
              f"{int(ev['stamp_ns']) / 1e9:.3f} s, odometer {ev.get('odom_m', math.nan):8.2f} m, "
              f"error vs truth {row.error_m:+.3f} m, score {row.score:.2f} ({row.method})", file=out, flush=True)

    try:
        listener = _Listener(lease.domain_id, namespace or "", on_event, lossless=lossless)
        det = procs.start(procs.node_command("detector_node", params_file=config_path("detector.yaml"),
                                             params={"references": [str(r) for r in refs], "lossless": lossless},
                                             ros_args=ns_args),
                          env, log_dir / "detector_node.log")
        sim_params = {"scenario": str(scenario), "mode": mode, "rate": float(rate), "wait_for_subscribers": 1,
                      "wait_timeout_s": 20.0, "stats_file": str(log_dir / "sim_stats.json"),
                      "lossless": lossless}
        sim_params.update(extra_sim_params or {})
        sim = procs.start(procs.node_command("sim_node", params_file=config_path("sim.yaml"), params=sim_params,
                                             ros_args=ns_args), env, log_dir / "sim_node.log")
        deadline = t_start + timeout_s
        while time.monotonic() < deadline:
            if det.poll() is not None:
                raise UserError(f"detector_node exited early (code {det.returncode}); log: "
                                f"{_tail(log_dir / 'detector_node.log')}")
            if sim.poll() is not None:
                break
            with lock:
                if all(not math.isnan(r.estimated_m) for r in rows.values()):
                    pass
            time.sleep(0.1)
        if sim.poll() is None:
            print("vbi-ros demo: timeout, stopping sim_node", file=out)
        elif sim.returncode != 0:
            raise UserError(f"sim_node failed (code {sim.returncode}): {_tail(log_dir / 'sim_node.log')}")
        # end of drive: wait for the detector to flush (it does after a few seconds of silence)
        wait_until = time.monotonic() + 5.0
        while time.monotonic() < min(wait_until, deadline + 3.0):
            with lock:
                if all(not math.isnan(r.estimated_m) for r in rows.values()):
                    break
            time.sleep(0.1)
        rc_sim = procs.stop(sim)
        rc_det = procs.stop(det)
        time.sleep(0.2)
    finally:
        for p in (sim, det):
            if p is not None and p.poll() is None:
                procs.stop(p, timeout_s=3.0)
        if listener is not None:
            listener.close()
        lease.release()
    stats = _read_json(log_dir / "sim_stats.json")
    # the detector logs each event's latency (data completing the window arrives -> published)
    import re
    latencies = re.findall(r"event latency ([0-9.na]+) s", _tail(log_dir / "detector_node.log", 10**7))
    for key, lat in zip(order, latencies):
        try:
            rows[key].latency_s = float(lat)
        except (KeyError, ValueError):
            pass
    detected = [r for r in rows.values() if not math.isnan(r.estimated_m)]
    _print_summary(list(rows.values()), stats, time.monotonic() - t_start, out)
    if rc_det != 0 or rc_sim != 0:
        print(f"vbi-ros demo: node exit codes sim_node={rc_sim} detector_node={rc_det}; logs in {log_dir}", file=out)
    ok = len(detected) == len(ends) and rc_det == 0 and rc_sim == 0
    if not ok or keep_logs:
        print(f"vbi-ros demo: node logs in {log_dir}", file=out)
    else:
        import shutil
        shutil.rmtree(log_dir, ignore_errors=True)
    return 0 if ok else 1


def _print_summary(rows: list[Row], stats: dict, wall_s: float, out: TextIO) -> None:
    print("", file=out)
    print(f"{'bridge':<8}{'end':<7}{'true m':>9}{'estimated m':>13}{'error m':>10}{'score':>8}{'latency s':>11}  method",
          file=out)
    for r in sorted(rows, key=lambda r: (r.true_m if not math.isnan(r.true_m) else 1e18, r.end)):
        if math.isnan(r.estimated_m):
            print(f"{r.bridge_id:<8}{r.end:<7}{r.true_m:>9.2f}{'missed':>13}{'':>10}{'':>8}", file=out)
        else:
            print(f"{r.bridge_id:<8}{r.end:<7}{r.true_m:>9.2f}{r.estimated_m:>13.3f}{r.error_m:>+10.3f}"
                  f"{r.score:>8.2f}{r.latency_s:>11.3f}  {r.method}", file=out)
    err = [abs(r.error_m) for r in rows if not math.isnan(r.estimated_m) and not math.isnan(r.true_m)]
    n = sum(not math.isnan(r.true_m) for r in rows)
    rtf = stats.get("real_time_factor", math.nan)
    p99 = stats.get("stamp_to_publish_delay", {}).get("p99_s", math.nan)
    print(f"detected {len(err)}/{n} bridge ends" + (f", max |error| {max(err):.3f} m" if err else "")
          + f"; sim_node real-time factor {rtf:.2f}, p99 stamp-to-publish {p99 * 1e3:.1f} ms; "
          f"wall {wall_s:.1f} s", file=out, flush=True)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _tail(path: Path, n: int = 800) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError:
        return "(no log)"
