"""Starting and stopping the nodes as child processes (used by ``vbi-ros demo``, tests, bench)."""
from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

NODE_MODULES = {"sim_node": "sim_node.sim_node", "detector_node": "vbi_ros.ros.detector_node"}


def node_command(node: str, ros_args: list[str] | None = None, params: dict | None = None,
                 params_file: str | Path | None = None, remaps: list[str] | None = None) -> list[str]:
    """``python -m <node module> --ros-args ...`` with this interpreter (works from a pip install)."""
    cmd = [sys.executable, "-m", NODE_MODULES[node], "--ros-args"]
    if params_file:
        cmd += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(f'"{x}"' if isinstance(x, (str, Path)) else str(x) for x in v) + "]"
        cmd += ["-p", f"{k}:={v}"]
    for r in remaps or []:
        cmd += ["-r", r]
    return cmd + list(ros_args or [])


def start(cmd: list[str], env: dict[str, str], log_path: str | Path | None = None,
          cwd: str | Path | None = None) -> subprocess.Popen:
    """Start a node (in ``cwd``, default ours); its stdout+stderr go to ``log_path`` (or are discarded)."""
    out = open(log_path, "wb") if log_path else subprocess.DEVNULL
    try:
        return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                cwd=cwd)
    finally:
        if log_path:
            out.close()


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGINT, wait; SIGTERM then SIGKILL only if it does not exit. Returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                return proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                return proc.wait()
    return proc.returncode
