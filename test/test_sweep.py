"""``vbi-ros sweep`` on a tiny grid: the detector path scores known truth; outputs and bad input."""
from __future__ import annotations

import csv
import math

import pytest

from vbi_ros.cli import main
from vbi_ros.commands.sweep import Cell, CellResult, build_cells, run_cell, summarise


def test_cell_on_the_smooth_road_is_found_within_10_cm():
    r = run_cell(Cell("smooth", 0, 14.0, 2.5))
    assert r.detected and r.false_events == 0
    assert abs(r.entry_err_m) < 0.10 and abs(r.exit_err_m) < 0.10
    assert r.method


def test_nobridge_cell_gives_no_event():
    r = run_cell(Cell("nobridge", 0, 12.0, None))
    assert not r.detected and r.false_events == 0


def test_grid_and_summary_statistics():
    cells = build_cells(["smooth", "A", "Aw"], 2, [10.0, 20.0], [0.0, 5.0])
    assert sum(c.case == "smooth" for c in cells) == 4
    assert sum(c.case == "A" for c in cells) == 8
    assert sum(c.case == "Aw" for c in cells) == 4 and all(c.noise_pct is None for c in cells if c.case == "Aw")
    res = [CellResult(Cell("smooth", 0, 10.0, 0.0), 0.02, -0.04, True),
           CellResult(Cell("smooth", 0, 11.0, 0.0), -0.06, 0.01, True),
           CellResult(Cell("resurfaced", 0, 10.0, None), detected=False)]
    s = summarise(res)
    assert s["smooth"]["entry_max"] == pytest.approx(0.06)
    assert s["smooth"]["entry_rms"] == pytest.approx(math.sqrt((0.02 ** 2 + 0.06 ** 2) / 2))
    assert s["smooth"]["pass"]
    assert s["resurfaced"]["entry_p95"] == math.inf and not s["resurfaced"]["pass"]


def test_cli_tiny_sweep_writes_csv_and_plots(tmp_path, capsys):
    out = tmp_path / "sw"
    rc = main(["sweep", "--cases", "smooth", "--speeds", "12", "--noise", "1", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "smooth" in text and "PASS" in text
    rows = list(csv.DictReader(open(out / "errors.csv")))
    assert len(rows) == 1 and rows[0]["detected"] == "1"
    assert abs(float(rows[0]["entry_err_m"])) < 0.1
    assert (out / "heatmap_smooth.png").stat().st_size > 1000
    assert (out / "histogram.png").stat().st_size > 1000


@pytest.mark.parametrize("argv,msg", [
    (["--cases", "smooth,Z"], "unknown case"),
    (["--seeds", "0"], "--seeds"),
    (["--speeds", "10,x"], "--speeds"),
    (["--noise", "-1"], "--noise"),
])
def test_cli_bad_options(tmp_path, capsys, argv, msg):
    rc = main(["sweep", *argv, "-o", str(tmp_path / "o")])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_sweep_exits_0_when_it_ran_and_check_makes_the_targets_the_exit_code(tmp_path, capsys):
    # a GPS offset far outside the search window: the pass is not found, the case misses its target
    argv = ["sweep", "--cases", "smooth", "--speeds", "12", "--noise", "1", "--gps-offset-m", "150", "--no-plots"]
    assert main(argv + ["-o", str(tmp_path / "a")]) == 0
    assert "FAIL" in capsys.readouterr().out
    assert main(argv + ["--check", "-o", str(tmp_path / "b")]) == 1
