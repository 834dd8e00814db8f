"""Modal damping ratios of an optimum (#26 item 4): each mode's damping ratio at the dampers'
low- and high-speed slopes against the closed form of a single mass, the thesis car's locked
suspension at 12 kN*s/m, and which bounds an optimum presses against."""

from __future__ import annotations

import math

import numpy as np
import pytest

from damper_casadi.analysis.modes import LOCKED_DAMPING_RATIO, modal_damping


def _single_mass(law):
    from damper_casadi.symbolic import Body, Coordinate, Damper, Spring, Topology, symbols

    m, k = symbols("m k")
    z = Coordinate("z", role="heave")
    top = Topology("mass", (z,), bodies=(Body("b", m, z),), elements=(Spring("s", z, 0, k), Damper("d", z, 0, law)))
    return top


def test_a_single_mass_has_the_closed_form_ratios_at_both_slopes():
    """zeta = c / (2 sqrt(k m)) with c the knee's c1 at rest and its c2 at high speed."""
    from damper_casadi.catalog import Model
    from damper_casadi.symbolic import KneeDamperLaw, symbols

    c1, c2, vt = symbols("c1 c2 vt")
    top = _single_mass(KneeDamperLaw(c1, c2, vt))
    values = {"m": 100.0, "k": 1.0e4, "c1": 2000.0, "c2": 500.0, "vt": 0.05}
    md = modal_damping(Model.from_topology(top, values))
    (mode,) = md["modes"]
    crit = 2 * math.sqrt(1.0e4 * 100.0)
    assert mode["freq_hz"] == pytest.approx(math.sqrt(100.0) / (2 * math.pi), rel=1e-12)
    assert mode["damping_ratio_low_speed"] == pytest.approx(2000.0 / crit, rel=1e-12)
    assert mode["damping_ratio_high_speed"] == pytest.approx(500.0 / crit, rel=1e-12)
    assert md["locked"] == []
    # past twice critical at either slope: locked, and the message says which slope and how much
    md = modal_damping(Model.from_topology(top, {**values, "c2": 5000.0}))
    assert len(md["locked"]) == 1 and "damping ratio 2.50 at the high-speed slopes" in md["locked"][0]
    assert 5000.0 / crit > LOCKED_DAMPING_RATIO


def test_a_law_without_slope_parameters_reports_its_rest_ratio_only():
    from damper_casadi.catalog import Model
    from damper_casadi.symbolic import SplineDamperLaw, symbols

    f = symbols("f1 f2 b1 b2")
    top = _single_mass(SplineDamperLaw((0.1, 0.2), f[:2], f[2:]))
    md = modal_damping(Model.from_topology(top, {"m": 100.0, "k": 1.0e4, "f1": 100.0, "f2": 150.0,
                                                 "b1": 100.0, "b2": 150.0}))
    (mode,) = md["modes"]
    assert mode["damping_ratio_high_speed"] is None and "no high-speed slope parameter" in md["high_speed"]
    # the rest slope is about the first segment's, 100 N / 0.1 m/s (both sides alike): the curve
    # passes through the points by way of control forces a few percent off them
    assert mode["damping_ratio_low_speed"] == pytest.approx(1000.0 / 2000.0, rel=0.03)


def test_the_thesis_car_at_12_kNs_per_m_is_locked_in_wheel_hop():
    """The grip optimum's 12 kN*s/m high-speed slopes are 4.5-5.7 times critical in wheel hop
    (the independent re-implementation's estimate from per-corner masses and rates); the
    bundled set's dampers are not locked anywhere."""
    from damper_casadi.catalog import Model

    car = Model.load("full_car_7dof", damper="knee")
    assert modal_damping(car)["locked"] == []
    md = modal_damping(car, {"c2f": 12000.0, "c2r": 12000.0, "c1f": 10.0, "c1r": 3000.0})
    hop = [m for m in md["modes"] if "wheel hop" in m["label"]]
    assert len(hop) == 4 and all(4.5 <= m["damping_ratio_high_speed"] <= 5.7 for m in hop)
    assert sum("wheel hop" in x for x in md["locked"]) == 4


def test_bound_pressure_reads_the_multiplier_sign():
    from damper_casadi.fit.result import FitResult

    r = FitResult(problem="p", model="m", success=True, status="Solve_Succeeded", iterations=1, wall_s=0.0,
                  params={"a": 10.0, "b": 5.0, "c": 1.0, "d": 3.0}, initial_params={}, objective=1.0,
                  initial_objective=1.0,
                  bounds={"a": (10.0, 100.0), "b": (0.0, 5.0), "c": (0.0, 1.0), "d": (0.0, 10.0)},
                  bound_multipliers={"a": -0.2, "b": 0.3, "c": 1e-10, "d": 0.0})
    assert r.on_bounds == {"a": "lower", "b": "upper", "c": "upper"}
    assert r.bound_pressure == {"a": True, "b": True, "c": False}
    notes = r.bound_notes()
    assert "a is on its lower bound and the optimum presses past it" in notes[0]
    assert "touching it" in notes[2]


def test_a_fit_reports_its_modes_and_the_bound_it_presses():
    """The quick roll2_linear fit presses its 10 kN*s/m upper bound (Ipopt's multiplier says
    so); the quick knee4 fit has its parameters inside their bounds but c1r, which presses its
    lower bound. Each result carries the optimum's modes."""
    import json

    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    r = build_problem(load_problem_spec("roll2_linear"), quick=True).solve()
    assert r.success and r.on_bounds == {"c": "upper"} and r.bound_pressure == {"c": True}
    d = json.loads(json.dumps(r.to_dict()))
    assert d["bound_pressure"] == {"c": True}
    assert d["modes"]["modes"] and all(m["damping_ratio_low_speed"] > 0 for m in d["modes"]["modes"])
    k4 = build_problem(load_problem_spec("full7_knee4"), quick=True).solve()
    assert k4.success and k4.on_bounds == {"c1r": "lower"} and k4.bound_pressure == {"c1r": True}
    assert all(abs(v) < k4.PUSH_TOL for k, v in k4.bound_multipliers.items() if k != "c1r")
    assert len(k4.modes["modes"]) == 7 and k4.modes["locked"] == []


@pytest.mark.parametrize("name, options", [("full_car_7dof", {"damper": "knee", "tyre_liftoff": True}),
                                           ("full_car_7dof", {"inerters": True, "anti_roll_bars": True}),
                                           ("half_car_4dof", {})])
def test_the_numeric_linearisation_is_the_symbolic_one(name, options):
    """analysis.linear.linearise (CasADi's exact derivatives of the emitted model, what the fits'
    modes use) against EquationsOfMotion.linearise (SymPy's symbolic Jacobians), at values away
    from the set's."""
    from damper_casadi.analysis.linear import linearise
    from damper_casadi.catalog import Model

    m = Model.cached(name, **options)
    vals = {k: v * (1.3 if k.startswith(("c", "k")) else 1.0) for k, v in m.values.items()}
    a, b = linearise(m, vals), m.eom.linearise(vals)
    np.testing.assert_allclose(a.q0, b.q0, rtol=1e-10, atol=1e-13)
    for k in "MCKB":
        A, B = np.asarray(getattr(a, k), float), np.asarray(getattr(b, k), float)
        np.testing.assert_allclose(A, B, rtol=1e-10, atol=1e-12 * max(np.abs(B).max(), 1.0))
