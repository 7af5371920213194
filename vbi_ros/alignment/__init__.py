"""From a raw distance window around a referenced bridge to an :class:`Alignment` (pure numpy/scipy).

Pipeline (one module a step):

====================  ===========================================================================
``gaps``              short NaN runs filled, long ones refused near the bridge or trimmed
``odometer``          the lag and scale correction: wheelbase-lag residual on the road before the
                      bridge, rear re-shift, :class:`OdometerMapping` live <-> reference metres
``wheel_inputs``      both axles inverted through the half-car (Eqs. 1-4, 8-9): u_1, u_2, du
``axle``              the rear axle identified when the road does not cancel (real axles differ)
``cache``             a reference's derived signals, kept in a :class:`ReferenceCache`
``fingerprint``       evidence 1: the road profile correlated with the reference's
``envelope``          evidence 2: the bridge's du energy envelope (coarse shift)
``kinks``             evidence 3: the ends as slope discontinuities of du, paired by the span
``checks``            bridge side active, road side quiet, energy on the span
``decision``          the choice among kink candidates around the different guesses
``hybrid``            methods ``auto`` / ``transient`` / ``fingerprint``
``paper``             method ``paper`` (the paper's cross-correlation, the baseline)
``registry``          the methods by name (:func:`register_method` for fakes and plug-ins)
``api``               :func:`align_window`, :func:`prepare_window` / :func:`to_live`
``ends``              :func:`estimate_ends`: bridge ends of one pass without a reference
====================  ===========================================================================

Contract with the detector: :mod:`vbi_ros.dsp.window` (``DistanceWindow``) and DESIGN.md.
"""
from vbi_ros._lazy import lazy_exports

_EXPORTS = {   # public name -> module (imported on first use: importing the package stays cheap)
    "active_stretches": "vbi_ros.alignment.ends",
    "align_window": "vbi_ros.alignment.api",
    "AlignConfig": "vbi_ros.alignment.types",
    "Alignment": "vbi_ros.alignment.types",
    "AlignParams": "vbi_ros.alignment.params",
    "CACHE_REFERENCES": "vbi_ros.alignment.cache",
    "correct_lag_and_scale": "vbi_ros.alignment.odometer",
    "DerivedReference": "vbi_ros.alignment.cache",
    "DistanceWindow": "vbi_ros.dsp.window",
    "EndEstimate": "vbi_ros.alignment.types",
    "EndsParams": "vbi_ros.alignment.params",
    "estimate_ends": "vbi_ros.alignment.ends",
    "fill_or_trim_gaps": "vbi_ros.alignment.gaps",
    "fill_short_gaps": "vbi_ros.alignment.gaps",
    "get_method": "vbi_ros.alignment.registry",
    "identify_rear_axle": "vbi_ros.alignment.axle",
    "method_names": "vbi_ros.alignment.registry",
    "OdometerMapping": "vbi_ros.alignment.odometer",
    "paper_maxmin_ends": "vbi_ros.alignment.ends",
    "paper_xcorr_align": "vbi_ros.alignment.paper",
    "prepare_reference": "vbi_ros.alignment.api",
    "prepare_window": "vbi_ros.alignment.api",
    "PreparedWindow": "vbi_ros.alignment.api",
    "ReferenceCache": "vbi_ros.alignment.cache",
    "ReferenceLike": "vbi_ros.alignment.types",
    "register_method": "vbi_ros.alignment.registry",
    "rescale_window": "vbi_ros.alignment.odometer",
    "road_residual": "vbi_ros.alignment.axle",
    "shared_cache": "vbi_ros.alignment.cache",
    "shift_rear": "vbi_ros.alignment.odometer",
    "span_energy_ratio": "vbi_ros.alignment.checks",
    "to_live": "vbi_ros.alignment.api",
    "unregister_method": "vbi_ros.alignment.registry",
    "wheel_input_lag_m": "vbi_ros.alignment.odometer",
    "window_signals": "vbi_ros.alignment.wheel_inputs",
    "WindowSettings": "vbi_ros.alignment.api",
    "WindowSignals": "vbi_ros.alignment.wheel_inputs",
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "CACHE_REFERENCES", "AlignConfig", "AlignParams", "Alignment", "DerivedReference", "DistanceWindow",
    "EndEstimate", "EndsParams", "OdometerMapping", "PreparedWindow", "ReferenceCache", "ReferenceLike",
    "WindowSettings", "WindowSignals", "active_stretches", "align_window", "correct_lag_and_scale",
    "estimate_ends", "fill_or_trim_gaps", "fill_short_gaps", "get_method", "identify_rear_axle",
    "method_names", "paper_maxmin_ends", "paper_xcorr_align", "prepare_reference", "prepare_window",
    "register_method", "rescale_window", "road_residual", "shared_cache", "shift_rear", "span_energy_ratio", "to_live",
    "unregister_method", "wheel_input_lag_m", "window_signals",
]
