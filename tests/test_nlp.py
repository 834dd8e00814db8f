"""The damper NLP: exact gradients, multiple shooting against simulation, convergence,
local optimality, the tyre objective, RK4 against CVODES."""

import numpy as np
import pytest

from damper_casadi import DamperCasadiError
from damper_casadi.fit.problem_file import build_problem, load_problem_spec
from damper_casadi.fit.tire import tire_optimum


@pytest.fixture(scope="module")
def knee4():
    # in CasADi's virtual machine (the quick knee4 fit otherwise runs its compiled sweep): these
    # tests hold the NLP's own step (fixed Newton iterations) against the converged one
    import dataclasses

    return dataclasses.replace(build_problem(load_problem_spec("full7_knee4"), quick=True), compiled=False)


@pytest.fixture(scope="module")
def knee4_ms(knee4):
    import dataclasses

    return dataclasses.replace(knee4, transcription="multiple_shooting")


@pytest.fixture(scope="module")
def knee4_result(knee4):
    return knee4.solve()


def test_tire_objective_reproduces_figure_4_11():
    t = tire_optimum()
    assert t.success
    assert round(t.lateral_g, 4) == 1.6168
    assert round(t.alpha_f_deg, 2) == 8.02
    assert round(t.alpha_r_deg, 2) == 7.69
    assert abs(t.dW_front_N) < 1e-6 and abs(t.dW_rear_N) < 1e-6


@pytest.mark.parametrize("transcription", ["multiple_shooting", "single_shooting"])
def test_ad_gradient_matches_central_differences(knee4, transcription):
    import dataclasses

    from damper_casadi.simulate import initial_state

    prob = dataclasses.replace(knee4, transcription=transcription)
    tr = prob.transcribe()
    x0 = initial_state(prob.model, prob.start_values())
    pval = tr.parameters(x0, 1e8)
    rng = np.random.default_rng(0)
    for _ in range(3):
        z = tr.z0 * rng.uniform(0.7, 1.3, tr.z0.size)
        if tr.single:
            w = z
            extra = []
        else:
            X = tr.initial_guess(z, x0) * (1 + 1e-3 * rng.normal(size=(tr.nx, tr.K)))
            w = np.concatenate([z, X.T.ravel()])
            extra = [int(z.size + 5), int(z.size + 3 * tr.nx + 2)]
        g = np.array(tr.gradient_fn(w, pval)).ravel()
        for i in list(range(z.size)) + extra:
            e = np.zeros_like(w)
            step = 1e-6 * max(1.0, abs(w[i]))
            e[i] = step
            fd = (float(tr.objective_fn(w + e, pval)) - float(tr.objective_fn(w - e, pval))) / (2 * step)
            assert g[i] == pytest.approx(fd, rel=1e-6, abs=1e-9 * max(1.0, abs(g).max()))


def test_multiple_and_single_shooting_reach_the_same_optimum(knee4_ms, knee4_result):
    r = knee4_ms.solve()
    assert r.success
    # continuity holds: the NLP's value is its own step's (the reported one, the converged step's,
    # is within the step check's tolerance of it)
    assert r.multiple_shooting_objective == pytest.approx(r.step_check["own_terms"]["||dW||"], rel=1e-9)
    assert r.multiple_shooting_objective == pytest.approx(r.objective, rel=1e-6)
    assert r.objective == pytest.approx(knee4_result.objective, rel=1e-6)
    for k, v in r.params.items():
        assert v == pytest.approx(knee4_result.params[k], rel=1e-3, abs=1e-3)


def test_converges_and_multiple_shooting_equals_simulation(knee4, knee4_result):
    r = knee4_result
    assert r.success and r.status == "Solve_Succeeded"
    # the NLP's own step, simulated, gives the NLP's value; the converged step's is 2e-7 from it
    assert r.multiple_shooting_objective == pytest.approx(r.step_check["own_terms"]["||dW||"], rel=1e-9)
    assert r.multiple_shooting_objective == pytest.approx(r.objective, rel=1e-6)
    assert r.step_check["pass"] and r.step_check["converged_stage_residual"] < 1e-8
    assert r.objective < r.initial_objective
    # the fitted parameters in SI, within their bounds
    for f in knee4.free:
        assert f.lower - 1e-9 <= r.params[f.name] <= f.upper + 1e-9


def test_optimum_is_a_local_minimum(knee4, knee4_result):
    r = knee4_result
    best = knee4.objective(r.params)
    for f in knee4.free:
        for rel in (-0.02, 0.02):
            v = dict(r.params)
            v[f.name] = min(max(v[f.name] * (1 + rel), f.lower), f.upper)
            if v[f.name] == r.params[f.name]:
                continue  # on a bound: only the feasible side is checked
            assert knee4.objective(v) >= best * (1 - 1e-9), (f.name, rel)


def test_rk4_matches_cvodes_on_the_fit_lap(knee4, knee4_result):
    from damper_casadi.simulate import simulate

    lap, roads = knee4.fit_inputs()
    vals = knee4.start_values()
    vals.update(knee4_result.params)
    a = simulate(knee4.model, lap, roads, vals, method="rk4")
    b = simulate(knee4.model, lap, roads, vals, method="cvodes")
    assert a.dW_norm == pytest.approx(b.dW_norm, rel=2e-3)


@pytest.mark.parametrize("name", ["roll2_linear", "half4_linear", "full7_linear", "full7_inerter"])
def test_bundled_stages_converge_from_their_starting_values(name):
    p = build_problem(load_problem_spec(name), quick=True)
    r = p.solve()
    assert r.status == "Solve_Succeeded", r.status
    assert r.objective <= r.initial_objective * (1 + 1e-9)


def test_infeasible_bounds_are_refused_before_solving(knee4):
    from damper_casadi.fit.problem import FitProblem, FreeParameter

    with pytest.raises(DamperCasadiError, match="bounds of c1f are infeasible"):
        FitProblem("bad", knee4.model, (FreeParameter("c1f", 10.0, 5.0),), knee4.lap, knee4.roads)
    with pytest.raises(DamperCasadiError, match="start value of c1f = 9000 lies outside its bounds"):
        FitProblem("bad", knee4.model, (FreeParameter("c1f", 10.0, 3000.0, 9000.0),), knee4.lap, knee4.roads)
    with pytest.raises(DamperCasadiError, match="has no parameter\\(s\\) cx"):
        FitProblem("bad", knee4.model, (FreeParameter("cx", 0, 1),), knee4.lap, knee4.roads)
    with pytest.raises(DamperCasadiError, match="too fast for the RK4 step"):
        FitProblem("bad", knee4.model, (FreeParameter("c1f", 10.0, 20000.0),), knee4.lap, knee4.roads).checked()


def test_a_solve_that_stops_early_is_reported_as_failed(knee4):
    import dataclasses

    from damper_casadi.fit.problem import SolveError

    # polish = False: L-BFGS's own stop (with the polish on, the stop is re-solved with the
    # exact Hessian on its own budget, tests/test_convergence.py)
    p = dataclasses.replace(knee4, max_iter=2, polish=False)
    r = p.solve()
    assert not r.success and r.status == "Maximum_Iterations_Exceeded"
    assert set(r.params) == {f.name for f in knee4.free}  # the last iterate is kept
    with pytest.raises(SolveError, match="did not converge \\(Maximum_Iterations_Exceeded\\)"):
        p.solve(raise_on_failure=True)
