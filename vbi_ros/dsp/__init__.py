"""Signal processing on the odometer-distance grid (no ROS): grid record, synchronisation, subtraction, wheel-input
inversion, kink profiles, discovery, bridge indicators."""
from vbi_ros._lazy import lazy_exports

_EXPORTS = {   # public name -> module (imported on first use)
    "DistanceWindow": "vbi_ros.dsp.window",
    "DistanceRing": "vbi_ros.dsp.subtraction",
    "JoinedChunk": "vbi_ros.dsp.subtraction",
    "SpatialPipeline": "vbi_ros.dsp.subtraction",
    "wheelbase_residual_m": "vbi_ros.dsp.subtraction",
    "FingerprintResult": "vbi_ros.dsp.fingerprint",
    "axle_transfer": "vbi_ros.dsp.fingerprint",
    "bandpass": "vbi_ros.dsp.fingerprint",
    "deconvolve_time": "vbi_ros.dsp.fingerprint",
    "fingerprint_shift": "vbi_ros.dsp.fingerprint",
    "highpass_gain": "vbi_ros.dsp.fingerprint",
    "wheel_inputs_multi": "vbi_ros.dsp.fingerprint",
    "KinkProfile": "vbi_ros.dsp.transient",
    "OnsetFit": "vbi_ros.dsp.transient",
    "fit_from_profile": "vbi_ros.dsp.transient",
    "kink_profile": "vbi_ros.dsp.transient",
    "onset_fit": "vbi_ros.dsp.transient",
    "Candidate": "vbi_ros.dsp.discovery",
    "DiscoveryConfig": "vbi_ros.dsp.discovery",
    "DiscoveryInfo": "vbi_ros.dsp.discovery",
    "discover": "vbi_ros.dsp.discovery",
    "discover_with_info": "vbi_ros.dsp.discovery",
    "IndicatorConfig": "vbi_ros.dsp.indicators",
    "bridge_indicators": "vbi_ros.dsp.indicators",
    "combine_spectra": "vbi_ros.dsp.indicators",
    "vehicle_exclusion_bands": "vbi_ros.dsp.indicators",
    "parabolic_offset": "vbi_ros.dsp.peaks",
}
__all__ = [
    "Candidate", "DiscoveryConfig", "DiscoveryInfo", "DistanceRing", "DistanceWindow", "FingerprintResult",
    "IndicatorConfig", "JoinedChunk", "KinkProfile", "OnsetFit", "SpatialPipeline", "axle_transfer",
    "bandpass", "bridge_indicators", "combine_spectra", "deconvolve_time", "discover", "discover_with_info",
    "fingerprint_shift", "fit_from_profile", "highpass_gain", "kink_profile", "onset_fit", "parabolic_offset",
    "vehicle_exclusion_bands", "wheel_inputs_multi", "wheelbase_residual_m",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
