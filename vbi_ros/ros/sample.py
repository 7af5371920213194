"""The demo's data: its route, the reference pass and the references of its bridges (no ROS import).

``bags/`` holds one sample drive (the demo route, zstd MCAP) and the references for its bridges,
made by ``python bags/make_sample.py`` (= :func:`make_sample`). A pip install has no ``bags/``:
:func:`demo_references` then builds the references on the fly from the packaged reference-pass
scenario into a cache directory (a few seconds, once).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from vbi_ros.errors import UserError

REPO_BAGS = Path(__file__).resolve().parents[2] / "bags"


def config_path(name: str) -> Path:
    """A file of the packaged config directory (``vbi_ros/config``)."""
    p = Path(str(resources.files("vbi_ros") / "config" / name))
    if not p.is_file():
        raise UserError(f"packaged config file {name} not found at {p}")
    return p


def demo_route() -> Path:
    return config_path("demo_route.yaml")


def demo_reference_scenario() -> Path:
    return config_path("demo_reference.yaml")


def surveyed_ends_odom(drive) -> dict[str, tuple[float, float]]:
    """Odometer reading when the FRONT axle was at each end of each bridge (a surveyed reference)."""
    t_truth, x_truth = np.asarray(drive.truth.t_s), np.asarray(drive.truth.chainage_m)
    t_odom, d_odom = np.asarray(drive.odom.t_s), np.asarray(drive.odom.distance_m)
    out = {}
    for b in drive.bridges:
        ends = []
        for c in (b.entry_chainage_m, b.exit_chainage_m):
            t = float(np.interp(c, x_truth, t_truth))
            ends.append(float(np.interp(t, t_odom, d_odom)))
        out[b.bridge_id] = (ends[0], ends[1])
    return out


def build_references(bag: Path, drive, out_dir: Path) -> list[Path]:
    """References for every bridge of a reference-pass bag, ends surveyed from the drive's truth.

    Exactly ``vbi-ros reference build BAG -o REF --bridge-id ID --entry-odom M --exit-odom M``.
    """
    from vbi_ros.cli import main as cli_main

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for bridge_id, (entry_m, exit_m) in surveyed_ends_odom(drive).items():
        out = out_dir / f"{bridge_id}.npz"
        rc = cli_main(["reference", "build", str(bag), "-o", str(out), "--bridge-id", bridge_id,
                       "--entry-odom", repr(entry_m), "--exit-odom", repr(exit_m)])
        if rc != 0:
            raise UserError(f"building the reference of {bridge_id} from {bag} failed (exit {rc})")
        paths.append(out)
    return paths


def _simulate(scenario: Path):
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate
    return simulate(load_scenario(scenario))


def make_references(out_dir: Path, scenario: Path | None = None) -> list[Path]:
    """Simulate the reference pass and build the references of its bridges into ``out_dir``."""
    from vbi_ros.bag.writer import write_drive_bag

    scenario = scenario or demo_reference_scenario()
    drive = _simulate(scenario)
    with tempfile.TemporaryDirectory(prefix="vbi_refpass_") as tmp:
        bag = write_drive_bag(drive, Path(tmp) / "reference_pass")
        return build_references(bag, drive, out_dir)


def make_sample(bags_dir: Path = REPO_BAGS, route: Path | None = None, reference: Path | None = None) -> dict:
    """(Re)generate ``bags/``: ``sample_drive/`` (the demo route, zstd) and ``references/``."""
    from vbi_ros.bag.writer import write_drive_bag

    bags_dir = Path(bags_dir)
    route = route or demo_route()
    refs_dir = bags_dir / "references"
    if refs_dir.exists():
        shutil.rmtree(refs_dir)
    refs = make_references(refs_dir, reference)
    drive = _simulate(route)
    bag = write_drive_bag(drive, bags_dir / "sample_drive", compression="zstd", overwrite=True)
    truth = {b.bridge_id: [b.entry_chainage_m, b.exit_chainage_m] for b in drive.bridges}
    (bags_dir / "sample_drive.truth.json").write_text(json.dumps(
        {"route": route.name, "bridges": truth, "surveyed_ends_odom_m": surveyed_ends_odom(drive)}, indent=1))
    return {"bag": bag, "references": refs}


def _fingerprint(*files: Path) -> str:
    h = hashlib.sha256()
    from vbi_ros import __version__
    h.update(__version__.encode())
    for f in files:
        h.update(Path(f).read_bytes())
    return h.hexdigest()[:16]


def demo_references(explicit: list[str] | None = None) -> list[Path]:
    """References for the demo: explicit paths, else ``bags/references`` of a checkout, else a cache."""
    if explicit:
        return [Path(p) for p in explicit]
    if (REPO_BAGS / "references").is_dir() and any((REPO_BAGS / "references").glob("*.npz")):
        return [REPO_BAGS / "references"]
    scenario = demo_reference_scenario()
    cache_root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vbi_ros"
    target = cache_root / f"demo_references_{_fingerprint(scenario)}"
    if not (target.is_dir() and any(target.glob("*.npz"))):
        import sys
        print(f"vbi-ros: building the demo's bridge references once (simulated reference pass) into {target}",
              file=sys.stderr, flush=True)
        tmp = Path(tempfile.mkdtemp(prefix="refs.", dir=_mkdir(cache_root)))
        make_references(tmp, scenario)
        try:
            os.replace(tmp, target)          # atomic: two demos building at once both end up fine
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
    return [target]


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p
