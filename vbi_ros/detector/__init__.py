"""The streaming detector: the Detector facade, its configuration, reference signatures, events, offline use."""
from vbi_ros._lazy import lazy_exports

_EXPORTS = {   # public name -> module (imported on first use)
    "Detector": "vbi_ros.detector.core",
    "check_compatible": "vbi_ros.detector.core",
    "DetectorConfig": "vbi_ros.detector.config",
    "load_detector_config": "vbi_ros.detector.config",
    "BridgeEvent": "vbi_ros.detector.events",
    "read_jsonl": "vbi_ros.detector.events",
    "write_jsonl": "vbi_ros.detector.events",
    "ReferenceSignature": "vbi_ros.detector.reference",
    "load_library": "vbi_ros.detector.reference",
    "load_reference": "vbi_ros.detector.reference",
    "make_reference": "vbi_ros.detector.reference",
    "save_reference": "vbi_ros.detector.reference",
    "GriddedPass": "vbi_ros.detector.offline",
    "detect_bag": "vbi_ros.detector.offline",
    "detect_batches": "vbi_ros.detector.offline",
    "gridded_batches": "vbi_ros.detector.offline",
    "gridded_pass": "vbi_ros.detector.offline",
    "interleave_batches": "vbi_ros.detector.offline",
    "iter_bag": "vbi_ros.detector.offline",
}
__all__ = [
    "BridgeEvent", "Detector", "DetectorConfig", "GriddedPass", "ReferenceSignature", "check_compatible",
    "detect_bag", "detect_batches", "gridded_batches", "gridded_pass", "interleave_batches", "iter_bag",
    "load_detector_config", "load_library", "load_reference", "make_reference", "read_jsonl",
    "save_reference", "write_jsonl",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
