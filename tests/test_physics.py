"""Closed forms: static equilibrium, unit-correct natural frequencies, RK4 against exp(At)."""

import numpy as np
import pytest
import scipy.linalg
from conftest import load_model

LB, IN, LBF = 0.45359237, 0.0254, 4.4482216152605
G = 9.80665


def test_quarter_car_static_equilibrium_closed_form():
    m = load_model("quarter_car_2dof", "thesis")
    v = m.values
    q0 = m.eom.static_equilibrium(v)
    x2 = -(v["m1"] + v["m2"]) * v["g"] / v["k2"]
    x1 = x2 - v["m1"] * v["g"] / v["k1"]
    np.testing.assert_allclose(q0, [x1, x2], rtol=1e-12)


def test_full_car_static_loads_carry_the_weight():
    m = load_model("full_car_7dof")
    v = m.values
    dyn = m.dynamics
    q0 = m.linear.q0
    y = np.array(dyn.outputs(np.concatenate([q0, np.zeros(7)]), np.zeros(7), m.p())).ravel()
    load = {c: y[dyn.output_index(f"tyre_{c}.load")] for c in ("lf", "lr", "rr", "rf")}
    total = (v["Mb"] + 2 * v["mf"] + 2 * v["mr"]) * v["g"]
    assert sum(load.values()) == pytest.approx(total, rel=1e-12)
    front = v["Mb"] * v["g"] * v["Lr"] / (v["Lf"] + v["Lr"]) / 2 + v["mf"] * v["g"]
    assert load["lf"] == pytest.approx(front, rel=1e-10)
    assert load["rf"] == pytest.approx(front, rel=1e-10)
    assert y[dyn.output_index("dW")] == pytest.approx(0, abs=1e-9)
    # Table 4.1 splits 310 lb front / 340 lb rear with the driver
    assert 2 * load["lf"] / LBF == pytest.approx(310, rel=1e-9)
    assert 2 * load["lr"] / LBF == pytest.approx(340, rel=1e-9)


def test_liftoff_tyres_barely_move_the_equilibrium():
    lin = load_model("full_car_7dof").linear
    soft = load_model("full_car_7dof", tyre_liftoff=True).linear
    # the blend carries ~w^2/(4F) = 0.15 N more than the linear tyre at the static load,
    # i.e. the wheels sit 0.15 N / kt = 1.5 um higher
    np.testing.assert_allclose(soft.q0, lin.q0, atol=3e-6)
    np.testing.assert_allclose(soft.K, lin.K, rtol=1e-3, atol=1e-3)  # tyre rate 2e-4 softer


def test_quarter_car_si_frequencies_closed_form():
    m1, m2 = 124 * LB, 31 * LB
    k1, k2 = 148 * LBF / IN, 550 * LBF / IN
    # m1 m2 w^4 - (m1 (k1 + k2) + m2 k1) w^2 + k1 k2 = 0
    a, b, c = m1 * m2, -(m1 * (k1 + k2) + m2 * k1), k1 * k2
    w2 = np.sort(np.roots([a, b, c]))
    r = load_model("quarter_car_2dof").modes()
    np.testing.assert_allclose([mm.omega_sq for mm in r.modes], w2, rtol=1e-12)
    assert r.modes[0].freq_hz == pytest.approx(2.94, rel=0.03)  # Appendix C: 2.94 Hz front
    assert not r.raw_units


def test_roll_model_si_closed_form():
    k = (1 / (1 / 148 + 1 / 550) + 1 / (1 / 126 + 1 / 550)) / 2 * LBF / IN
    L, Ixx, Mb = 24.5 * IN, 2.056e5 * LB * IN**2, 650 * LB
    r = load_model("roll_2dof").modes()
    np.testing.assert_allclose(r.omegas, sorted([np.sqrt(4 * k / Mb), np.sqrt(4 * k * L**2 / Ixx)]), rtol=1e-12)


def test_full_car_si_frequencies_are_physical():
    r = load_model("full_car_7dof").modes()
    f = {m.label: m.freq_hz for m in r.modes}
    assert set(f) == {
        "pitch", "heave", "roll",
        "rear wheel hop, in phase", "rear wheel hop, out of phase (left vs right)",
        "front wheel hop, in phase", "front wheel hop, out of phase (left vs right)",
    }
    assert 2.6 <= f["heave"] <= 2.95  # Appendix C: sprung natural frequency 2.94 Hz front, 2.6 Hz rear
    for lab, hz in f.items():
        if "wheel hop" in lab:
            assert 13 <= hz <= 15.5
    # the raw thesis set is low by ~sqrt(12) for wheel hop and heave, ~19.6 for roll and pitch
    raw = {m.label: m.omega for m in load_model("full_car_7dof", "thesis").modes().modes}
    si = {m.label: m.omega for m in r.modes}
    assert si["front wheel hop, in phase"] / raw["front wheel hop, in phase"] == pytest.approx(np.sqrt(12), rel=0.02)
    assert si["roll"] / raw["roll"] == pytest.approx(np.sqrt(12 * 32.17), rel=0.03)
    assert si["pitch"] / raw["pitch"] == pytest.approx(np.sqrt(12 * 32.17), rel=0.03)


def test_rk4_step_matches_the_exact_linear_solution():
    m = load_model("quarter_car_2dof")
    lm, dyn, p = m.linear, m.dynamics, m.p()
    n = 2
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(lm.M, lm.K), -np.linalg.solve(lm.M, lm.C)]])
    dx0 = np.array([0.01, -0.002, 0.0, 0.1])
    x = np.concatenate([lm.q0, np.zeros(n)]) + dx0
    h, steps = 1e-3, 500
    for _ in range(steps):
        x = np.array(dyn.rk4_step(x, [0.0], p, h)).ravel()
    exact = np.concatenate([lm.q0, np.zeros(n)]) + scipy.linalg.expm(A * h * steps) @ dx0
    np.testing.assert_allclose(x, exact, rtol=0, atol=1e-9)
