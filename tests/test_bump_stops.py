"""Bump and droop stops (#37 item 6): the element's closed form, a car that rides as before
where it does not touch them, the time on them reported, and a map's travel placing them."""

import dataclasses

import numpy as np
import pytest
import sympy as sp

from damper_casadi.fit.problem_file import build_problem, load_problem_spec
from damper_casadi.fit.result import stop_times
from damper_casadi.symbolic import BumpStop


def _force(stop, ext):
    x = sp.Symbol("x")
    s = BumpStop("s", x, 0, stop["k"], stop["gap"], stop["gap_r"], width=stop["w"])
    f = sp.lambdify([x], s.force(), "numpy")
    return np.asarray(f(np.asarray(ext, dtype=float)), dtype=float)


def test_the_stop_is_a_smooth_spring_past_its_gaps():
    stop = {"k": 2.0e5, "gap": 0.025, "gap_r": 0.03, "w": 0.001}
    assert abs(_force(stop, [0.0])[0]) < 1e-9  # nothing at the ride height: the car sits where it did
    # the closed form: k (softplus(x) - its value at the ride height), x past the gap
    def ramp(x):
        return stop["w"] * np.log1p(np.exp(x / stop["w"]))

    for c in (0.02, 0.03, 0.04):  # (the droop stop's tail, far from its gap, pulls a little less there)
        bump = ramp(c - 0.025) - ramp(-0.025)
        droop = ramp(-c - 0.03) - ramp(-0.03)
        assert -_force(stop, [-c])[0] == pytest.approx(2.0e5 * (bump - droop), rel=1e-9)
    # and far past the gap, the rate times the compression past it (to the smoothing's w^2/4x)
    assert -_force(stop, [-0.045])[0] == pytest.approx(2.0e5 * 0.02, rel=1e-3)
    assert _force(stop, [0.05])[0] == pytest.approx(2.0e5 * 0.02, rel=1e-3)  # the droop stop pulls
    # 10 mm (ten widths) inside both gaps the force is at most the softplus tails', k w exp(-d/w)
    # each: 0.009 N, against the 200 N of a millimetre on the stop
    inside = _force(stop, np.linspace(-0.015, 0.02, 50))
    assert np.max(np.abs(inside)) <= 2 * 2.0e5 * 0.001 * np.exp(-10)
    e = np.linspace(-0.04, 0.04, 4001)
    f = _force(stop, e)
    assert np.all(np.diff(f) >= -1e-9)  # a tension rising with extension: never pulls the wrong way
    assert np.max(np.abs(np.diff(f, 2))) < 2.0e5 * (e[1] - e[0]) ** 2 / 0.001  # no kink sharper than its width


def _knee4(quick=True, **fixed):
    spec = load_problem_spec("full7_knee4")
    spec = dataclasses.replace(spec, options={**spec.options, "bump_stops": True}, fixed={**spec.fixed, **fixed})
    return build_problem(spec, quick=quick)


def test_a_car_with_stops_it_never_reaches_rides_as_one_without():
    with_stops = _knee4()
    without = build_problem(load_problem_spec("full7_knee4"), quick=True)
    tr = with_stops.simulate()
    times = stop_times(tr)
    assert set(times) == {"stop_lf", "stop_lr", "stop_rr", "stop_rf"}
    assert all(t["bump_pct"] == 0.0 and t["rebound_pct"] == 0.0 for t in times.values())
    # the same car at its ride height (the stops' softplus tails add 1e-11 of their rate there)
    from damper_casadi.analysis.modes import modal_damping

    f1 = [m["freq_hz"] for m in modal_damping(with_stops.model)["modes"]]
    f0 = [m["freq_hz"] for m in modal_damping(without.model)["modes"]]
    assert np.allclose(f1, f0, rtol=1e-9)
    # and on the lap (whose first cornering takes the rear within 2 mm of its stops) within 0.2 %
    assert with_stops.objective_value() == pytest.approx(without.objective_value(), rel=2e-3)


def test_time_on_the_stops_is_reported():
    p = _knee4(gap_bump_f=0.002, gap_reb_f=0.002)  # 2 mm of front travel: the lap leans on them
    times = stop_times(p.simulate())
    assert times["stop_lf"]["bump_pct"] > 5 and times["stop_rf"]["rebound_pct"] > 5
    assert times["stop_lf"]["max_force_N"] > 100
    assert times["stop_lr"]["bump_pct"] == 0.0  # the rear keeps its inch


def test_a_maps_travel_places_the_stops(tmp_path):
    from damper_casadi.dyno.damper_map import DamperMap, read_map
    from damper_casadi.studies.clicks import click_search

    table = np.array([[[1500.0, 700.0, 0.05]], [[3000.0, 900.0, 0.05]]])
    m = DamperMap("knee", ("c1", "c2", "vt"), ("N*s/m", "N*s/m", "m/s"), ("click", "other"),
                  ((0.0, 1.0), (0.0,)), (False, False), table, np.zeros((2, 1)), travel_bump=0.0016,
                  travel_rebound=0.0016)
    m.write(tmp_path / "m.toml")
    back = read_map(tmp_path / "m.toml")
    assert back.travel_bump == 0.0016 and back.travel_rebound == 0.0016
    res = click_search(_knee4().checked(), {"front": back}, motion_ratio=0.8, exhaustive_limit=10)
    row = res.ranked[0]
    assert row["params"]["gap_bump_f"] == pytest.approx(0.002) and row["params"]["gap_reb_f"] == pytest.approx(0.002)
    assert row["stops"]["stop_lf"]["bump_pct"] > 0  # the table shows the settings that ride on the stops
    assert "on stops" in res.format_table()
