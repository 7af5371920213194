"""Pictures that do not mislead: the plot draws the matched reference where the detector found the
bridge; the report headlines the detector's error and a frequency trend with its standard error."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / "bags" / "sample_drive"
B1 = REPO / "bags" / "references" / "B1.npz"


@pytest.mark.skipif(not BAG.exists(), reason="sample drive missing")
def test_plot_draws_the_matched_reference_at_the_detectors_entry(tmp_path, capsys):
    from vbi_ros.cli import main
    from vbi_ros.commands.plot import matched_reference
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.reference import load_reference

    ref = load_reference(B1)
    shift, ev = matched_reference(BAG, ref, DetectorConfig())
    assert ev.odom_m == pytest.approx(50.0, abs=0.02)          # the surveyed entry (sample_drive.truth.json)
    assert ref.entry_m + shift == pytest.approx(ev.odom_m, abs=1e-9)
    rc = main(["plot", str(BAG), "--reference", str(B1), "-o", str(tmp_path / "p.png")])
    err = capsys.readouterr().err
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 10_000
    assert f"entry at {ev.odom_m:.2f} m" in err, err


def test_trend_standard_error_matches_the_textbook_formula():
    from vbi_ros.fleet.aggregate import trend_with_error
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 2.5, 8)
    f = 4.0 - 0.05 * t + rng.normal(0.0, 0.02, t.size)
    got = trend_with_error(t, f)
    slope, intercept = np.polyfit(t, f, 1)
    resid = f - (slope * t + intercept)
    se = math.sqrt(resid @ resid / (t.size - 2) / np.sum((t - t.mean()) ** 2))
    assert got["trend_hz_per_day"] == pytest.approx(slope, rel=1e-12)
    assert got["trend_se_hz_per_day"] == pytest.approx(se, rel=1e-12)
    exact = trend_with_error(t, 4.0 - 0.05 * t)
    assert exact["trend_se_hz_per_day"] == pytest.approx(0.0, abs=1e-12)


def test_report_headlines_the_detectors_error_not_the_gps_spread(tmp_path):
    import json

    from vbi_ros.fleet.report import write_report
    bridge = {"bridge_id": "B1", "n_passes": 8, "vehicles": ["bus042"],
              "entry": {"along_m": {"mad": 6.863, "median": 0.0}, "truth_chainage_m": {"mad": 0.003, "median": 0.0},
                        "latitude": 48.1, "longitude": 11.5},
              "exit": {"along_m": {"mad": 7.1, "median": 30.0}, "truth_chainage_m": {"mad": 0.004, "median": 30.0}},
              "span_odom_m": {"median": 30.0, "mad": 0.002},
              "indicator": {"frequency_hz": 4.1, "trend_hz_per_day": -0.058, "trend_se_hz_per_day": 0.021,
                            "per_pass_frequency_hz": {"mad": 0.05}},
              "passes": [{"stamp_ns": 1_767_225_600_000_000_000 + k * 27_000_000_000_000, "peak_frequency_hz": 4.1,
                          "band_energy": 1.0, "entry_along_m": 1.0 * k, "exit_along_m": 30.0 + k}
                         for k in range(8)]}
    (tmp_path / "bridges.json").write_text(json.dumps({"version": 1, "bridges": [bridge]}))
    html = write_report(tmp_path).read_text()
    row = html.split("<tr><td>B1</td>")[1].split("</tr>")[0]
    cells = [c.split("</td>")[0] for c in row.split("<td>")]
    assert cells[1:5] == ["8", "1", "0.003", "0.004"]              # detector error first ...
    assert "-0.0580 ± 0.0210" in row and "6.863 / 7.100" in cells[-1]   # ... GPS spread last
