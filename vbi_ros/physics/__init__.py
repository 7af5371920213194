"""The VBI simulator's physics: the half-car (Eqs. 1-6, the one vehicle model), the FEM beam (Eq. 7), the coupled
Newmark solve (Eqs. 8-9), closed forms for tests, ISO 8608 roads."""
from vbi_ros._lazy import lazy_exports

_EXPORTS = {   # public name -> module (imported on first use)
    "static_state": "vbi_ros.physics.vehicle",
    "tyre_input_matrix": "vbi_ros.physics.vehicle",
    "tyre_properties": "vbi_ros.physics.vehicle",
    "vehicle_frequencies_hz": "vbi_ros.physics.vehicle",
    "vehicle_matrices": "vbi_ros.physics.vehicle",
    "BeamModel": "vbi_ros.physics.beam",
    "assemble_beam": "vbi_ros.physics.beam",
    "beam_frequencies_hz": "vbi_ros.physics.beam",
    "beam_modes": "vbi_ros.physics.beam",
    "CoupledResult": "vbi_ros.physics.coupled",
    "simulate_coupled": "vbi_ros.physics.coupled",
}
__all__ = [
    "BeamModel", "CoupledResult", "assemble_beam", "beam_frequencies_hz", "beam_modes", "simulate_coupled",
    "static_state", "tyre_input_matrix", "tyre_properties", "vehicle_frequencies_hz", "vehicle_matrices",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
