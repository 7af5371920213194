"""Detector.reconfigure: live changes of the detection config (the ROS node's parameter updates)."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / "bags" / "sample_drive"


@pytest.mark.skipif(not BAG.exists(), reason="sample drive missing")
def test_min_score_raised_mid_drive_stops_the_next_bridge_events():
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.core import Detector
    from vbi_ros.detector.offline import detect_batches, iter_bag
    from vbi_ros.detector.reference import load_library

    refs = load_library([REPO / "bags" / "references"])
    events_all = detect_batches(iter_bag(BAG), refs, DetectorConfig())
    assert [(e.bridge_id, e.event) for e in events_all] == [("B1", "entry"), ("B1", "exit"), ("B2", "entry"),
                                                             ("B2", "exit")]
    det = Detector(refs, DetectorConfig())
    seen = []

    def batches():
        for b in iter_bag(BAG):
            yield b
            if len(seen) == 0 and det.diagnostics()["events"] >= 2:    # B1 done: raise the bar live
                seen.append(det.reconfigure({"min_score": 1.0}))
    got = detect_batches(batches(), refs, DetectorConfig(), detector=det)
    assert seen and seen[0].min_score == 1.0 and det.config.min_score == 1.0
    assert [(e.bridge_id, e.event) for e in got] == [("B1", "entry"), ("B1", "exit")]
    assert "below 1.0" in det.diagnostics()["last_reason"]


def test_reconfigure_refuses_with_a_reason():
    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.core import Detector

    det = Detector([], DetectorConfig())
    with pytest.raises(ValueError, match="step_m.*fixed"):
        det.reconfigure({"step_m": 0.02})
    with pytest.raises(ValueError, match="wheelbase_m"):
        det.reconfigure({"wheelbase_m": 3.0})
    with pytest.raises(ValueError, match="search_m"):
        det.reconfigure({"search_m": -10.0})
    with pytest.raises(ValueError, match="history"):
        det.reconfigure({"search_m": 400.0})
    assert det.config == DetectorConfig()            # nothing changed by a refused call
    assert det.reconfigure({"search_m": 20.0, "min_score": 0.7}).search_m == 20.0 == det.config.search_m
