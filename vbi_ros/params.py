"""Physical parameters of the vehicle and the bridges (paper Tables I and II as defaults).

All quantities in SI units; names carry the unit. Up is positive everywhere.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from vbi_ros.validation import require_non_negative, require_positive

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class VehicleParams:
    """Half-car (rigid sprung body with bounce and pitch, two unsprung masses), Table I.

    Axle 1 is the front axle at ``d1_m`` ahead of the centre of gravity, axle 2 the rear
    at ``d2_m`` behind it; the wheelbase is ``d1_m + d2_m``.

    The paper states ``I_s = m_s d1 d2`` in Eqs. 1-2 but Table I gives 65 000 kg m^2
    (``m_s d1 d2`` = 63 281 kg m^2). We keep the body's bounce and pitch as independent DOFs
    with the tabulated ``pitch_inertia_kgm2`` and take the contact force from the tyre spring,
    ``P_i = W_i + k_ui (u_i - z_ui)`` (``W_i`` the static axle load), which equals Eqs. 5-6
    exactly when ``I_s = m_s d1 d2``; this is also what VBI-2D does.
    """

    body_mass_kg: float = 18000.0
    pitch_inertia_kgm2: float = 65000.0
    suspension_damping_front_nspm: float = 1.0e4
    suspension_damping_rear_nspm: float = 1.0e4
    suspension_stiffness_front_npm: float = 1.0e6
    suspension_stiffness_rear_npm: float = 1.0e6
    axle_mass_front_kg: float = 1100.0
    axle_mass_rear_kg: float = 1100.0
    tyre_stiffness_front_npm: float = 3.5e6
    tyre_stiffness_rear_npm: float = 3.5e6
    tyre_damping_front_nspm: float = 0.0
    tyre_damping_rear_nspm: float = 0.0
    d1_m: float = 1.875
    d2_m: float = 1.875
    gravity_mps2: float = GRAVITY_MPS2

    @property
    def wheelbase_m(self) -> float:
        return self.d1_m + self.d2_m

    @property
    def static_axle_loads_n(self) -> tuple[float, float]:
        """Static wheel loads W_1, W_2 (N, positive = pressing down on the road)."""
        L = self.wheelbase_m
        g = self.gravity_mps2
        w1 = (self.body_mass_kg * self.d2_m / L + self.axle_mass_front_kg) * g
        w2 = (self.body_mass_kg * self.d1_m / L + self.axle_mass_rear_kg) * g
        return w1, w2

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + self.axle_mass_front_kg + self.axle_mass_rear_kg

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first non-physical field."""
        positive = [
            "body_mass_kg", "pitch_inertia_kgm2", "suspension_stiffness_front_npm",
            "suspension_stiffness_rear_npm", "axle_mass_front_kg", "axle_mass_rear_kg",
            "tyre_stiffness_front_npm", "tyre_stiffness_rear_npm", "d1_m", "d2_m",
        ]
        require_positive(self, "vehicle", positive)
        require_non_negative(self, "vehicle", ["suspension_damping_front_nspm", "suspension_damping_rear_nspm",
                                               "tyre_damping_front_nspm", "tyre_damping_rear_nspm"])


@dataclass(frozen=True)
class TrafficVehicle:
    """Another vehicle on the road at the same time (issue 14; :mod:`vbi_ros.physics.traffic`):
    constant axle loads moving at constant speed in the instrumented vehicle's direction."""

    axle_loads_n: tuple[float, ...] = (80e3, 120e3)   # downward, front axle first
    axle_spacing_m: tuple[float, ...] = (5.0,)         # from each axle to the next one back
    speed_mps: float = 10.0
    front_start_m: float = -60.0                       # chainage of its front axle at t = 0

    def validate(self, where: str = "traffic") -> None:
        if len(self.axle_spacing_m) != len(self.axle_loads_n) - 1:
            raise ValueError(f"{where}.axle_spacing_m needs one entry fewer than axle_loads_n")
        if not all(p > 0 for p in self.axle_loads_n) or not all(d > 0 for d in self.axle_spacing_m):
            raise ValueError(f"{where}: axle loads and spacings must be positive")
        if not self.speed_mps > 0:
            raise ValueError(f"{where}.speed_mps must be positive, got {self.speed_mps!r}")


@dataclass(frozen=True)
class BridgeParams:
    """Simply supported Euler-Bernoulli beam (Eq. 7) discretised with Hermite elements, Table II.

    ``start_chainage_m`` is the chainage of the entry support along the route.
    Rayleigh damping is specified as one ratio ``damping_ratio`` applied to modes 1 and 2.
    """

    bridge_id: str = "P30"
    span_m: float = 30.0
    n_elements: int = 15
    mass_per_length_kgpm: float = 3000.0
    flexural_rigidity_nm2: float = 1.56e10
    damping_ratio: float = 0.0
    start_chainage_m: float = 0.0
    interior_supports_m: tuple[float, ...] = ()   # continuous deck: extra supports, metres from the entry

    @property
    def end_chainage_m(self) -> float:
        return self.start_chainage_m + self.span_m

    def validate(self, where: str = "bridge") -> None:
        require_positive(self, where, ["span_m", "mass_per_length_kgpm", "flexural_rigidity_nm2"])
        if not (isinstance(self.n_elements, int) and self.n_elements >= 1):
            raise ValueError(f"{where}.n_elements must be an integer >= 1, got {self.n_elements!r}")
        if not (0.0 <= self.damping_ratio < 1.0):
            raise ValueError(f"{where}.damping_ratio must be in [0, 1), got {self.damping_ratio!r}")
        le = self.span_m / self.n_elements
        for i, x in enumerate(self.interior_supports_m):
            k = x / le
            if not (0.0 < x < self.span_m) or abs(k - round(k)) > 1e-6:
                raise ValueError(f"{where}.interior_supports_m[{i}] = {x!r} must lie strictly inside the "
                                 f"span on an element node (every {le:g} m)")


@dataclass(frozen=True)
class RouteParams:
    """Route geometry: straight road from an origin, chainage 0 at (lat0, lon0).

    Chainage c maps to ``lat = lat0 + c cos(h)/R``, ``lon = lon0 + c sin(h)/(R cos lat0)`` (degrees,
    R = 6 378 137 m, heading h clockwise from north; default east).
    """

    origin_lat_deg: float = 36.08
    origin_lon_deg: float = 140.11
    heading_deg: float = 90.0
    bridges: tuple[BridgeParams, ...] = field(default_factory=lambda: (BridgeParams(),))
