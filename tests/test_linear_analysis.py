"""Root locus, damped modes, RMS response to a random road, frequency response (issue 6).

Reference results: the thesis's quarter-car benchmark (section 4.6.1.2, Eq. 4.16-4.17), the
undamped modes of the foundation issue, the quarter-car closed forms for white-noise road
velocity, and a Monte Carlo simulation of the same linear system.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from conftest import load_model

from damper_casadi.analysis.linear import state_space
from damper_casadi.analysis.random_road import frequency_response, optimal_damping, rms_response, road_intensity
from damper_casadi.analysis.rootlocus import damped_modes, root_locus
from damper_casadi.cli import main
from damper_casadi.errors import AnalysisError


def quarter_thesis():
    m = load_model("quarter_car_2dof", "thesis")
    v = m.values
    assert (v["m1"], v["m2"], v["k1"], v["k2"]) == (250.0, 40.0, 15000.0, 150000.0)
    return m


def characteristic_polynomial(m1, m2, k1, k2, c):
    """Denominator of Eq. 4.16: (m1 s^2 + c s + k1)(m2 s^2 + c s + k1 + k2) - (c s + k1)^2."""
    return np.array([m1 * m2, c * (m1 + m2), m1 * (k1 + k2) + m2 * k1, c * k2, k1 * k2])


def test_eq_4_17_coefficients():
    """Divided by m1 m2 the denominator is s^4 + 4185 s^2 + 2.25e5 + c (0.029 s^3 + 15 s), as
    the thesis prints (its printed gain term 'K(s^3 + 150 s + 0.29 s^3)' is garbled)."""
    p = characteristic_polynomial(250, 40, 15000, 150000, 1.0) / (250 * 40)
    assert p[2] == pytest.approx(4185) and p[4] == pytest.approx(2.25e5)
    assert p[1] == pytest.approx(0.029) and p[3] == pytest.approx(15)


def test_root_locus_equals_closed_form_along_the_whole_sweep():
    m = quarter_thesis()
    rl = root_locus(m, "c", to=20000.0)
    assert rl.gains[0] == 0 and rl.gains[-1] == 20000 and len(rl.gains) > 100
    worst = 0.0
    for g, poles in zip(rl.gains, rl.poles):
        roots = np.roots(characteristic_polynomial(250, 40, 15000, 150000, g))
        ours = np.sort_complex(poles)
        # match each closed-form root to its nearest swept pole
        err = max(np.min(np.abs(ours - r)) for r in roots) / np.max(np.abs(roots))
        worst = max(worst, err)
    assert worst < 1e-8, worst


@pytest.mark.parametrize("name, params", [("quarter_car_2dof", "thesis"), ("roll_2dof", "thesis"),
                                          ("half_car_4dof", "thesis"), ("full_car_7dof", "thesis"),
                                          ("full_car_7dof", "unm_fsae_2007")])
def test_undamped_end_equals_modal_analysis(name, params):
    m = load_model(name, params)
    rl = root_locus(m, "all", to=1000.0)
    modes = m.modes()
    start = rl.table(0)
    assert [p.zeta for p in start] == pytest.approx([0.0] * len(start), abs=1e-9)
    np.testing.assert_allclose([p.wn for p in start], modes.omegas, rtol=1e-9)
    assert [p.label for p in start] == [md.label for md in modes.modes]


def test_branches_are_smooth_after_refinement():
    m = load_model("full_car_7dof")
    rl = root_locus(m, "all", to=5000.0, max_move=0.02)
    P = rl.poles
    step = np.abs(np.diff(P, axis=0)) / np.maximum(np.abs(P[1:]), np.abs(P[:-1]))
    assert np.max(step) <= 0.02 + 1e-12
    # the gain in the thesis's sense: the mean of the dampers' coefficients, in proportion
    assert rl.parameters == ("cf", "cr")


def test_front_rear_and_named_gains_and_errors():
    m = load_model("full_car_7dof")
    front = root_locus(m, "front", to=2000.0)
    assert front.parameters == ("cf",)
    kf = root_locus(m, "kf", start=1000.0, to=m.values["kf"])
    assert kf.gain_unit == "N/m" and kf.gains[0] == 1000.0
    with pytest.raises(AnalysisError, match="unknown gain 'cx'"):
        root_locus(m, "cx")
    with pytest.raises(AnalysisError, match="no front dampers"):
        root_locus(load_model("half_car_4dof"), "front")
    with pytest.raises(AnalysisError, match="must end above its start"):
        root_locus(m, "all", to=-5.0)


def test_damped_modal_table():
    m = load_model("full_car_7dof")
    poles = damped_modes(m)
    assert len(poles) == 7
    assert {p.label for p in poles} == {md.label for md in m.modes().modes}
    ss = state_space(m)
    ev = np.linalg.eigvals(ss.A)
    for p in poles:
        assert np.min(np.abs(ev - p.s)) < 1e-9 * abs(p.s)
        assert p.zeta == pytest.approx(-p.s.real / abs(p.s)) and 0 < p.zeta < 1
        assert p.overshoot_pct == pytest.approx(100 * np.exp(-p.zeta * np.pi / np.sqrt(1 - p.zeta**2)))


# --- random road -------------------------------------------------------------------------


def closed_form_variances(m1, m2, k1, k2, c, W):
    """Quarter car, white road velocity of intensity W (Lyapunov solved by hand)."""
    M = m1 + m2
    travel = W * M / (2 * c)
    tyre = W * (c**2 * k2 * M**2 + k1**2 * M**3 - 2 * k1 * k2 * m1 * m2 * M + k2**2 * m1**2 * m2) / (2 * c * m1**2)
    acc = W * (c**2 * k2 + k1**2 * M) / (2 * c * m1**2)
    return travel, tyre, acc


def test_quarter_car_rms_equals_closed_form():
    m = quarter_thesis()
    W = road_intensity("C", 25.0)
    r = rms_response(m, W, filter_hz=1e-4)
    t, f, a = closed_form_variances(250, 40, 15000, 150000, m.values["c"], W)
    assert r.rms["spring.travel"] == pytest.approx(np.sqrt(t), rel=1e-6)
    assert r.rms["tyre.dynamic_load"] == pytest.approx(np.sqrt(f), rel=1e-6)
    assert r.rms["body.acceleration"] == pytest.approx(np.sqrt(a), rel=1e-6)


def test_quarter_car_optimal_damping_equals_textbook():
    """Minimum dynamic tyre load at c = sqrt(k1^2 M^3 - 2 k1 k2 m1 m2 M + k2^2 m1^2 m2) / (sqrt(k2) M),
    minimum body acceleration at c = k1 sqrt(M / k2) (M = m1 + m2); travel falls with c."""
    m = quarter_thesis()
    m1, m2, k1, k2 = 250.0, 40.0, 15000.0, 150000.0
    M = m1 + m2
    c_tyre = np.sqrt(k1**2 * M**3 - 2 * k1 * k2 * m1 * m2 * M + k2**2 * m1**2 * m2) / (np.sqrt(k2) * M)
    c_acc = k1 * np.sqrt(M / k2)
    kw = {"filter_hz": 1e-4}
    assert optimal_damping(m, "tyre.dynamic_load", **kw)["value"] == pytest.approx(c_tyre, rel=1e-5)
    assert optimal_damping(m, "body.acceleration", **kw)["value"] == pytest.approx(c_acc, rel=1e-5)
    assert optimal_damping(m, "spring.travel", **kw)["at_bound"]


def monte_carlo_variances(res, dt: float, chains: int, steps: int, burn: int, seed: int):
    """Exact discretisation of the augmented linear system (Van Loan), independent chains."""
    A, G, C = res.A, res.G, res.C
    n = A.shape[0]
    Qc = res.intensity * G @ G.T
    F = scipy.linalg.expm(np.block([[-A, Qc], [np.zeros((n, n)), A.T]]) * dt)
    Phi = F[n:, n:].T
    Qd = Phi @ F[:n, n:]
    w, V = np.linalg.eigh((Qd + Qd.T) / 2)  # semidefinite: few noise sources drive many states
    L = V * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(seed)
    x = np.zeros((n, chains))
    acc = np.zeros((C.shape[0], chains))
    for k in range(steps):
        x = Phi @ x + L @ rng.standard_normal((n, chains))
        if k >= burn:
            acc += (C @ x) ** 2
    per_chain = acc / (steps - burn)
    return per_chain.mean(axis=1), per_chain.std(axis=1, ddof=1) / np.sqrt(chains)


@pytest.mark.parametrize("name, dt", [("quarter_car_2dof", 0.005), ("full_car_7dof", 0.004)])
def test_rms_agrees_with_monte_carlo_simulation(name, dt):
    """100 independent chains of 80 s after a 8 s burn-in: the Monte Carlo standard error of
    each variance is about 1-3 %; every variance agrees within 4 standard errors."""
    m = load_model(name)
    res = rms_response(m, road_intensity("B", 20.0), speed=20.0, road_class="B")
    steps = int(round(88 / dt))
    mean, se = monte_carlo_variances(res, dt, chains=100, steps=steps, burn=int(round(8 / dt)), seed=1)
    var = np.array([res.rms[k] ** 2 for k in res.rms])
    z = np.abs(mean - var) / se
    assert np.all(se / var < 0.05), dict(zip(res.rms, se / var))
    assert np.all(z < 4.0), dict(zip(res.rms, z))


def test_four_wheel_road_is_stationary_with_coherent_tracks():
    m = load_model("full_car_7dof")
    W = road_intensity("B", 20.0)
    a = rms_response(m, W, speed=20.0, road_class="B", filter_hz=0.01).rms
    b = rms_response(m, W, speed=20.0, road_class="B", filter_hz=0.001).rms
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-3), k
    with pytest.raises(AnalysisError, match="no road inputs"):
        rms_response(load_model("roll_2dof"), W)
    with pytest.raises(AnalysisError, match="not asymptotically stable"):
        rms_response(m, W, values={"cf": 0.0, "cr": 0.0}, speed=20.0)


def test_frequency_response_equals_eq_4_16():
    """Body acceleration per road displacement = s^2 X1/Y with X1/Y of Eq. 4.16."""
    m = quarter_thesis()
    f = np.array([0.3, 1.17, 3.0, 10.2, 40.0])
    fr = frequency_response(m, outputs=("body.acceleration", "tyre.dynamic_load"), freq_hz=f)
    m1, m2, k1, k2, c = 250.0, 40.0, 15000.0, 150000.0, m.values["c"]
    s = 2j * np.pi * f
    den = (m1 * s**2 + c * s + k1) * (m2 * s**2 + c * s + k1 + k2) - (c * s + k1) ** 2
    x1 = k2 * (c * s + k1) / den
    np.testing.assert_allclose(fr.H[:, 0, 0], s**2 * x1, rtol=1e-10)
    # tyre load = k2 (y - x2), x2/Y = k2 (m1 s^2 + c s + k1) / den
    x2 = k2 * (m1 * s**2 + c * s + k1) / den
    np.testing.assert_allclose(np.abs(fr.H[:, 1, 0]), np.abs(k2 * (1 - x2)), rtol=1e-10)


# --- CLI -----------------------------------------------------------------------------------


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, *capsys.readouterr()


def test_cli_root_locus_json_and_plot(capsys, tmp_path):
    rc, out, err = _cli(capsys, "root-locus", "full_car_7dof", "--out", tmp_path / "rl.png", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["gain"] == "all" and len(d["final_poles"]) == 7
    assert {"damping_ratio", "wn_rad_s", "freq_hz", "overshoot_pct", "label"} <= set(d["final_poles"][0])
    assert (tmp_path / "rl.png").stat().st_size > 20_000


def test_cli_rms_json_optimal_and_bode(capsys, tmp_path):
    rc, out, err = _cli(capsys, "rms", "quarter_car_2dof", "--road-class", "C", "--speed", "15", "--optimal",
                        "--bode", tmp_path / "b.png", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["rms"]["tyre.dynamic_load"]["unit"] == "N"
    assert d["optimal_damping_N_s_m"]["spring.travel"]["at_bound"]
    assert (tmp_path / "b.png").exists()
    rc, out, err = _cli(capsys, "rms", "full_car_7dof", "--road-intensity", "1e-4", "--json")
    assert rc == 0 and json.loads(out)["road_model"] == "tracks"


@pytest.mark.parametrize("argv, message", [
    (["root-locus", "full_car_7dof", "--gain", "zz"], "unknown gain 'zz'"),
    (["rms", "roll_2dof"], "has no road inputs"),
    (["rms", "full_car_7dof", "--road-class", "Q"], "road class 'Q'"),
    (["rms", "full_car_7dof", "--optimal"], "--optimal needs a model with one damping parameter"),
    (["rms", "nosuch"], "unknown model 'nosuch'"),
])
def test_cli_bad_input(capsys, argv, message):
    rc, out, err = _cli(capsys, *argv)
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err


# --- the thesis's root loci (section 5.1) ----------------------------------------------------


def test_figure_5_2_branch_frequencies():
    """2DOF roll: branches start at 0.80877 rad/s (roll) and 3.2554 rad/s (heave)."""
    rl = root_locus(load_model("roll_2dof", "thesis"), "all", values={"c": 21.6})
    start = {p.label: p.wn for p in rl.table(0)}
    assert start["roll"] == pytest.approx(0.80877, abs=5e-6)
    assert start["heave"] == pytest.approx(3.2554, abs=5e-5)


def test_figures_5_6_and_5_10_wheel_modes_critically_damped_at_the_thesis_optimum():
    """'The third and fourth modes are critically damped, while the first and second have very
    little damping' (4DOF, c = 330) and 'the last four modes are critically damped, while the first
    three have very little damping' (7DOF, Cf = 426, Cr = 239), in the thesis's raw set."""
    half = root_locus(load_model("half_car_4dof", "thesis"), "all", values={"c": 330.0}).table()
    full = root_locus(load_model("full_car_7dof", "thesis"), "all", values={"cf": 426.0, "cr": 239.0}).table()
    for table in (half, full):
        wheel = [p for p in table if "wheel hop" in p.label]
        body = [p for p in table if "wheel hop" not in p.label]
        assert wheel and all(p.zeta == 1.0 for p in wheel)
        assert body and all(p.zeta < 0.45 for p in body)
        assert min(p.zeta for p in body if "heave" in p.label) < 0.1
