"""Where sim_node's drive comes from: a scenario file (simulated now) or a recorded drive bag."""
from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any

from vbi_ros.errors import ScenarioError, UserError

from .playlist import Playlist, load_bag


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Scenario overrides from node parameters; NaN / negative = keep the scenario's value."""

    noise_pct: float = math.nan
    noise_sigma_mps2: float = math.nan
    gps_offset_m: float = math.nan
    gps_sigma_m: float = math.nan
    seed: int = -1

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "seed":
                if v >= 0:
                    out[f.name] = int(v)
            elif not math.isnan(v):
                out[f.name] = float(v)
        return out


def _replace_path(obj: Any, dotted: str, value: Any) -> Any:
    """``dataclasses.replace`` along a dotted attribute path of nested (frozen) dataclasses."""
    head, _, rest = dotted.partition(".")
    if not hasattr(obj, head):
        raise AttributeError(dotted)
    if rest:
        return dataclasses.replace(obj, **{head: _replace_path(getattr(obj, head), rest, value)})
    return dataclasses.replace(obj, **{head: value})


# candidate attribute paths of each override in the scenario object, first match wins
_OVERRIDE_PATHS = {
    "noise_pct": ("sensors.noise_pct", "sensors.imu.noise_pct", "noise_pct"),
    "noise_sigma_mps2": ("sensors.noise_sigma_mps2", "sensors.imu.sigma_mps2", "sensors.imu_sigma_mps2",
                         "noise_sigma_mps2"),
    "gps_offset_m": ("sensors.gps_offset_m", "sensors.gps.offset_m", "gps_offset_m"),
    "gps_sigma_m": ("sensors.gps_sigma_m", "sensors.gps.sigma_m", "gps_sigma_m"),
    "seed": ("seed", "sensors.seed"),
}


def apply_overrides(scenario: Any, overrides: Overrides) -> Any:
    """The scenario with the overrides applied; an override the scenario has no field for is an error."""
    for name, value in overrides.as_dict().items():
        for path in _OVERRIDE_PATHS[name]:
            try:
                scenario = _replace_path(scenario, path, value)
                break
            except (AttributeError, TypeError):
                continue
        else:
            raise ScenarioError(f"override {name}: the scenario has no such field")
    return scenario


def simulate_to_bag(scenario_path: str | Path, overrides: Overrides, out_dir: Path) -> tuple[Path, Any]:
    """Simulate a scenario file (issue 2 API) and write its drive bag; returns (bag path, drive)."""
    from vbi_ros.bag.writer import write_drive_bag
    from vbi_ros.scenario import load_scenario
    from vbi_ros.simulate import simulate

    scenario = apply_overrides(load_scenario(scenario_path), overrides)
    drive = simulate(scenario)
    bag = out_dir / "drive"
    write_drive_bag(drive, bag)
    return bag, drive


def load_source(scenario: str, bag: str, overrides: Overrides, save_bag: str = "") -> Playlist:
    """The playlist for sim_node: ``bag`` if given, else the simulated ``scenario``."""
    if bag and scenario:
        raise UserError("give either the 'scenario' or the 'bag' parameter, not both")
    if bag:
        if overrides.as_dict():
            raise UserError("noise/GPS/seed overrides need a scenario; a bag is played as recorded")
        return load_bag(bag)
    if not scenario:
        raise UserError("sim_node needs a 'scenario' (YAML) or a 'bag' parameter")
    if save_bag:
        out = Path(save_bag)
        out.parent.mkdir(parents=True, exist_ok=True)
        from vbi_ros.bag.writer import write_drive_bag
        from vbi_ros.scenario import load_scenario
        from vbi_ros.simulate import simulate
        drive = simulate(apply_overrides(load_scenario(scenario), overrides))
        write_drive_bag(drive, out)
        return load_bag(out)
    with tempfile.TemporaryDirectory(prefix="vbi_sim_") as tmp:
        path, _ = simulate_to_bag(scenario, overrides, Path(tmp))
        return load_bag(path)
