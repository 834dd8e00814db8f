"""The bound no passive strut can beat (#40 item 4): the H2-optimal active suspension on the
screen's linear quarter car, checked against an independent Riccati solve of the whole system,
against the passive damper written as the same feedback, and for optimality among gains."""

import math

import numpy as np
import pytest
import scipy.linalg

from damper_casadi.studies.search_bounds import active_bound, actuator_matrix, closed_loop, lqr_h2
from damper_casadi.studies.search_screen import Screen, base_values, candidate_model, run_screen
from damper_casadi.studies.topology_search import load_search


@pytest.fixture(scope="module")
def quarter():
    """Smith & Wang's quarter car with its conventional strut (screened for comfort), its road
    filter, and the actuator at the strut: ``(spec, rows, sc, system)``."""
    spec = load_search("smith_wang_quarter")
    rows = run_screen(spec)
    conv = next(c for c in spec.candidates() if c.conventional)
    model, _ = candidate_model(spec, conv, damper="linear", values=base_values(spec, dict(conv.options)))
    sc = Screen(model, spec.measure, spec.road_class, spec.speed, [])
    return spec, rows, sc, model


def _undamped(sc, model, c_opt):
    A0, B0, C0, D0 = sc.matrices({"c": 0.0})
    Aa, G, Ca, T, _ = sc.augmented(A0, B0, C0, D0)
    Bu_car, _, _ = actuator_matrix(model, C0, {**model.values, "c": c_opt})
    nr = Aa.shape[0] - A0.shape[0]
    Bu = T @ np.vstack([Bu_car, np.zeros((nr, 1))])
    Da = np.array([Bu_car[i] for _, i in sc.rows]) / math.sqrt(len(sc.rows))
    return Aa, Bu, G, Ca, Da, C0, T, nr


def test_the_passive_damper_as_feedback_is_the_screens_own_measure(quarter):
    """u = -c v_rel on the undamped car is the conventional strut: the closed loop's measure is
    the screen's value at c, its force the damper's (the actuator, its direction and its
    feedthrough into the body's acceleration are right)."""
    spec, rows, sc, model = quarter
    conv = next(r for r in rows if r["conventional"])
    c = conv["params"]["c"]
    Aa, Bu, G, Ca, Da, C0, T, nr = _undamped(sc, model, c)
    n = model.dynamics.nx // 2
    J = C0[model.dynamics.output_index("damper.velocity"), n:]
    K_car = np.concatenate([np.zeros(n), c * J])[None, :]
    K = np.hstack([K_car, np.zeros((1, nr))]) @ np.linalg.inv(T)
    out = closed_loop(Aa, Bu, G, sc.W, Ca, Da, K)
    assert math.sqrt(out["J"]) == pytest.approx(conv["value"], rel=1e-8)


def test_the_partitioned_riccati_equals_a_whole_solve_and_python_control(quarter):
    """The Riccati equation of the car and the Sylvester equation of the road's feedforward give
    the gain an independent solve of the whole system gives (with a road filter fast enough for
    it), and python-control's lqr on the car alone."""
    import control

    spec, rows, sc, model = quarter
    Aa, Bu, G, Ca, Da, *_ = _undamped(sc, model, 1000.0)
    nr = Aa.shape[0] - model.dynamics.nx
    Af = Aa.copy()
    Af[-nr:, -nr:] -= 5.0 * np.eye(nr)  # a road pole at -5 1/s: a whole solve can take it
    rho = 1e-5
    ours = lqr_h2(Af, Bu, G, sc.W, Ca, Da, rho, exo=range(Af.shape[0] - nr, Af.shape[0]))
    R = Da.T @ Da + rho * np.eye(1)
    P = scipy.linalg.solve_continuous_are(Af, Bu, Ca.T @ Ca, R, s=Ca.T @ Da)
    K = np.linalg.solve(R, Bu.T @ P + Da.T @ Ca)
    np.testing.assert_allclose(ours["K"], K, rtol=1e-6, atol=1e-9 * np.max(np.abs(K)))
    c = slice(0, Af.shape[0] - nr)
    Kc, _, _ = control.lqr(Af[c, c], Bu[c], Ca[:, c].T @ Ca[:, c], R, Ca[:, c].T @ Da)
    np.testing.assert_allclose(ours["K"][:, c], Kc, rtol=1e-5, atol=1e-8 * np.max(np.abs(Kc)))


def test_the_active_gain_is_optimal_among_gains_and_beats_the_passive_at_its_force(quarter):
    spec, rows, sc, model = quarter
    b = active_bound(spec, rows)
    conv = next(r for r in rows if r["conventional"])
    assert b["force_rms_N"]["damper"] == pytest.approx(b["force_budget_rms_N"], rel=1e-6)
    assert b["value"] < conv["value"] and b["gain_pct"] > max(r["gain_pct"] for r in rows)  # 52.9 % against 10.5 %
    assert 0 < b["best_passive_share_pct"] < 100 and b["best_passive"] == rows[0]["network"]
    Aa, Bu, G, Ca, Da, *_ = _undamped(sc, model, conv["params"]["c"])
    nr = Aa.shape[0] - model.dynamics.nx
    road = range(Aa.shape[0] - nr, Aa.shape[0])
    opt = lqr_h2(Aa, Bu, G, sc.W, Ca, Da, b["rho"], road)

    def cost(K):
        out = closed_loop(Aa, Bu, G, sc.W, Ca, Da, K)
        return out["J"] + b["rho"] * float(np.sum(out["force_ms"]))

    best = cost(opt["K"])
    rng = np.random.default_rng(5)
    for _ in range(8):  # any other gain costs more
        dK = rng.normal(size=opt["K"].shape) * 1e-2 * np.abs(opt["K"]).max()
        assert cost(opt["K"] + dK) > best


def test_the_search_reports_the_bound_beside_the_networks(tmp_path, capsys):
    import json

    from damper_casadi.cli import main

    assert main(["search", "smith_wang_quarter", "--screen-only", "--networks", "c,(c|k1)-b", "--out",
                 str(tmp_path)]) == 0
    said = capsys.readouterr().out
    assert "bound  active (H2 full-state feedback)" in said and "reaches" in said
    report = json.loads((tmp_path / "smith_wang_quarter_search.json").read_text())
    act = report["bounds"]["active"]
    assert act["gain_pct"] > 0 and act["rho"] > 0 and act["what"].startswith("H2-optimal")


def test_the_semi_active_simulation_of_the_passive_damper_is_its_stationary_covariance(quarter):
    """With c_sky = c_ground = c the semi-active damper is the passive one, a linear loop: its
    simulated mean square is the discretised closed loop's stationary value (within the
    realisation's sampling error), and that is the screen's continuous value (within what the
    force held over 2 ms changes)."""
    from damper_casadi.studies.search_bounds import semi_active_simulation

    spec, rows, sc, model = quarter
    conv = next(r for r in rows if r["conventional"])
    c = conv["params"]["c"]
    sim = semi_active_simulation(spec, conv, seconds=60.0)
    z2, _ = sim["loop"](sim["x0"], sim["E"], [c, c])
    simulated = math.sqrt(float(z2) / sim["steps"])
    Jv = sim["Jb"] + sim["Jw"]
    Phi_cl = sim["Phi"] - c * sim["Gam"] @ Jv
    P = scipy.linalg.solve_discrete_lyapunov(Phi_cl, sim["L"] @ sim["L"].T)
    Cl = sim["Cz"] - c * sim["Dz"] @ Jv
    stationary = math.sqrt(float(np.trace(Cl @ P @ Cl.T)))
    assert simulated == pytest.approx(stationary, rel=0.06)   # 60 s of one realisation
    assert stationary == pytest.approx(conv["value"], rel=0.02)  # the held force over 2 ms


def test_the_semi_active_bound_lies_between_the_passive_and_the_active(quarter):
    from damper_casadi.studies.search_bounds import semi_active_bound

    spec, rows, sc, model = quarter
    semi = semi_active_bound(spec, rows, seconds=60.0)
    act = active_bound(spec, rows)
    best_passive = max(r["gain_pct"] for r in rows)
    assert best_passive < semi["gain_pct"] < act["gain_pct"]  # measured: 10.5 < 32.3 < 52.9 %
    assert semi["value"] < semi["conventional_simulated"] and all(f > 0 for f in semi["force_rms_N"].values())


def test_the_active_bounds_spectrum_integrates_to_its_value():
    """The closed loop's spectrum that the spectra plot draws has the active bound's mean
    square for its area (to the 600-point grid's 1 %)."""
    from damper_casadi.studies.search_bounds import active_spectrum
    from damper_casadi.studies.search_screen import BAND_FREQUENCIES, run_screen_at

    spec = load_search("smith_wang_quarter", networks="c", screen_only=True, sets={"k": "40 kN/m"})
    rows = run_screen_at(spec, [{}])[0]
    act = active_bound(spec, rows)
    S = active_spectrum(spec, rows, act["rho"])
    assert np.trapezoid(S, BAND_FREQUENCIES) == pytest.approx(act["value"] ** 2, rel=0.01)
