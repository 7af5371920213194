"""A second vehicle on the bridge (issue 14, vbi_ros.physics.traffic) against closed forms:
its moving load against Fryba's modal series, and both vehicles together against the
superposition of static loads on a stiff, slow, damped case."""
from __future__ import annotations

import numpy as np
import pytest

from vbi_ros.params import BridgeParams, TrafficVehicle, VehicleParams
from vbi_ros.physics.analytical import moving_force_deflection_m, ss_beam_static_deflection_m
from vbi_ros.physics.beam import assemble_beam
from vbi_ros.physics.traffic import traffic_deflection_m
from vbi_ros.scenario import scenario_from_dict
from vbi_ros.simulate import simulate


def test_a_moving_load_matches_frybas_series_on_an_undamped_beam():
    b = BridgeParams(bridge_id="B", span_m=25.0, n_elements=24, mass_per_length_kgpm=3000.0,
                     flexural_rigidity_nm2=1.2e10, damping_ratio=0.0, start_chainage_m=0.0)
    v, p = 18.0, 100e3
    tv = TrafficVehicle(axle_loads_n=(p,), axle_spacing_m=(), speed_mps=v, front_start_m=0.0)
    t = np.arange(0.0, 2.5 * b.span_m / v, 1e-3)
    mid = np.full(t.size, 12.5)
    y = traffic_deflection_m(assemble_beam(b), [tv], t, mid, 0.0)          # up positive
    ref = -moving_force_deflection_m(12.5, t, b.span_m, b.flexural_rigidity_nm2,
                                     b.mass_per_length_kgpm, v, p)          # Fryba: down positive
    assert np.max(np.abs(ref)) > 1e-3
    assert np.max(np.abs(y - ref)) < 0.01 * np.max(np.abs(ref))          # during and after the crossing
    # off the deck no deflection is read
    assert np.all(traffic_deflection_m(assemble_beam(b), [tv], t, np.full(t.size, -1.0), 0.0) == 0.0)


@pytest.mark.parametrize("x_front_m", [8.0, 10.0, 12.0])
def test_two_vehicles_on_a_stiff_slow_deck_add_up_to_the_static_deflection(x_front_m):
    """The instrumented half-car (static axle loads) and a 200 kN two-axle truck crawl over a
    stiff, 5 % damped 20 m deck together: the midspan deflection is the static one of all four
    axle loads (superposition, Euler-Bernoulli closed form)."""
    b = {"bridge_id": "B1", "span_m": 20.0, "n_elements": 20, "mass_per_length_kgpm": 3000.0,
         "flexural_rigidity_nm2": 1.0e10, "damping_ratio": 0.05, "start_chainage_m": 0.0}
    v = 0.5
    truck = {"axle_loads_n": [80e3, 120e3], "axle_spacing_m": [5.0], "speed_mps": v, "front_start_m": -1.0}
    sc = {"name": "two", "seed": 1, "start_m": -2.0, "end_m": 24.0, "vehicle_dynamics": False,
          "bridges": [b], "road": {"type": "smooth"}, "speed": v, "traffic": [truck]}
    tr = simulate(scenario_from_dict(sc)).trace
    veh = VehicleParams()
    g, mb, w = veh.gravity_mps2, veh.body_mass_kg, veh.wheelbase_m
    loads = [(mb * veh.d2_m / w + veh.axle_mass_front_kg) * g, (mb * veh.d1_m / w + veh.axle_mass_rear_kg) * g,
             80e3, 120e3]
    k = int(np.argmin(np.abs(tr.x_front_m - x_front_m)))
    xt = -1.0 + v * tr.t_s[k]
    pos = [tr.x_front_m[k], tr.x_front_m[k] - w, xt, xt - 5.0]
    assert all(0.0 < x < 20.0 for x in pos)                      # all four axles on the deck
    static = ss_beam_static_deflection_m(10.0, 20.0, 1.0e10, loads, pos)
    assert tr.midspan_disp_m[k] == pytest.approx(-static, rel=2e-3)
    alone = ss_beam_static_deflection_m(10.0, 20.0, 1.0e10, loads[:2], pos[:2])
    assert static > 1.5 * alone                                   # the truck adds a good part


def test_traffic_with_a_bad_axle_list_is_refused_naming_the_field():
    from vbi_ros.errors import ScenarioError
    with pytest.raises(ScenarioError, match=r"traffic\[0\]"):
        scenario_from_dict({"traffic": [{"axle_loads_n": [1e4, 1e4], "axle_spacing_m": []}]})
