"""Bundled problems converge whatever the last bits of the arithmetic: each quick variant
reaches Solve_Succeeded from its own start and from starts perturbed by a relative 1e-6 and
1e-3, with the same objective to 1e-6 (an L-BFGS stop short of success is polished with the
exact Hessian, FitProblem.polish); a compiled fit gives the same on one thread and on two.

The 1 s lap's L-BFGS stop was knife-edge: on other machines full7_knee6 ended
Solved_To_Acceptable_Level after 90 iterations where it succeeded on the developer's, and
from a start moved by 1e-3 it does so here too."""

import dataclasses
import time

import numpy as np
import pytest

from damper_casadi.fit.problem_file import build_problem, load_problem_spec, problem_names

PERTURBATIONS = (0.0, 1e-6, 1e-3)

#: Problems not yet robust on the quick lap (none now). full7_asym_knee_grip was, with
#: L-BFGS: a different optimum from each start (1.07675, 1.07729, 1.07865 g after 139-550
#: iterations), its exact Hessian in CasADi's virtual machine took over ten minutes, and the
#: compiled exact Hessian found a "Solve_Succeeded" at a point whose converged simulation failed
#: (its sweep's steps had not converged there). Now the problem's quick variant takes the
#: compiled exact Hessian, every step of a compiled sweep and simulation is iterated to
#: convergence, and a sweep with a step left unconverged is an evaluation error to Ipopt.
NOT_YET_ROBUST: tuple = ()


def _perturbed(problem, rel: float, seed: int = 7):
    """The problem with every free parameter's start moved by up to ``rel`` (relative), kept
    inside its bounds."""
    if rel == 0.0:
        return problem
    rng = np.random.default_rng(seed)
    free = tuple(dataclasses.replace(f, initial=float(np.clip(problem.start_value(f) * (1 + rel * rng.uniform(-1, 1)),
                                                              f.lower, f.upper)))
                 for f in problem.free)
    return dataclasses.replace(problem, free=free)


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in problem_names() if n not in NOT_YET_ROBUST])
def test_every_bundled_problem_converges_from_perturbed_starts(name):
    base = build_problem(load_problem_spec(name), quick=True)
    objectives = []
    for rel in PERTURBATIONS:
        res = _perturbed(base, rel).solve()
        assert res.status == "Solve_Succeeded", (name, rel, res.status, res.iterations, res.options.get("polish"))
        assert np.isfinite(res.objective)
        objectives.append(res.objective)
    np.testing.assert_allclose(objectives, objectives[0], rtol=1e-6, err_msg=name)


@pytest.mark.slow
def test_an_lbfgs_stop_short_of_success_is_polished_with_the_exact_hessian():
    """full7_knee6 on the 1 s lap with L-BFGS held to 10 iterations (it needs about 30): the stop
    is Maximum_Iterations_Exceeded on every machine, the polish from its last iterate finishes in
    a few Newton iterations at the optimum a full solve reaches, and the result says so."""
    full = build_problem(load_problem_spec("full7_knee6"), quick=True)
    base = dataclasses.replace(full, max_iter=10)
    raw = dataclasses.replace(base, polish=False).solve()
    assert raw.status == "Maximum_Iterations_Exceeded" and raw.iterations == 10 and not raw.success
    res = base.solve()
    assert res.status == "Solve_Succeeded" and res.success
    pol = res.options["polish"]
    assert pol["first_status"] == raw.status and pol["first_iterations"] == raw.iterations
    assert pol["first_objective"] == pytest.approx(raw.objective, rel=1e-12)
    assert pol["polish_status"] == "Solve_Succeeded" and 0 < pol["polish_iterations"] <= 30  # measured 20
    assert res.iterations == raw.iterations + pol["polish_iterations"]
    assert res.objective < raw.objective  # the stop was not the optimum
    assert res.objective == pytest.approx(full.solve().objective, rel=1e-6)
    assert res.initial_params == raw.initial_params  # the result keeps the original start
    assert "polish" not in raw.options  # polish = False keeps L-BFGS's own stop, reported as failed
    with pytest.raises(Exception, match="threads"):
        dataclasses.replace(base, threads=0)


@pytest.mark.needs_cc  # CI has one
def test_a_compiled_exact_hessian_fit_is_the_same_on_one_and_two_threads():
    """The exact Hessian's directions (one per free parameter) run on ``threads`` threads:
    the numbers, the status and the iterations do not depend on it (the RK4 numerics of
    tests/test_sweep.py, whose compiled library the session's cache already holds)."""
    spec = load_problem_spec("full7_knee4")
    spec = dataclasses.replace(spec, integrator="rk4", initial_state="rest",
                               free={k: (lo, min(hi, 3000.0), ini) for k, (lo, hi, ini) in spec.free.items()})
    prob = dataclasses.replace(build_problem(spec, quick=True), hessian="exact", compiled=True)
    for rel in PERTURBATIONS:
        runs = [_perturbed(dataclasses.replace(prob, threads=n), rel).solve() for n in (1, 2)]
        assert [r.status for r in runs] == ["Solve_Succeeded"] * 2, rel
        assert runs[0].options["compiled"] and runs[1].options["compiled"]
        assert runs[0].objective == pytest.approx(runs[1].objective, rel=1e-12)
        assert runs[0].iterations == runs[1].iterations


@pytest.mark.needs_cc
def test_run_quick_builds_its_compiled_stage_in_the_background():
    """The quick run's grip stage compiles its exact Hessian's sweeps (compile = "always"): a
    background process started with the run builds them while the first stages solve, and that
    stage waits for it (the L-BFGS and Gauss-Newton stages' sweeps build at -O0 in their own
    stage: a process each as well slowed a warm quick run from 23 to 30 s on two cores).
    On the full lap (every full-car stage compiles) one process builds the stages after the
    first two fits in order, at the lowest priority, and no stage waits for it (the build
    cache's lock does); nothing with compiled=False."""
    import os

    from damper_casadi.pipeline import IN_ORDER, STAGES, _start_prefetches, stage_variants

    variants = stage_variants(STAGES)
    procs = _start_prefetches(STAGES, variants, True, None, None)
    full = _start_prefetches(STAGES, variants, False, None, None)
    try:
        assert set(procs) == {"full7_grip_knee4"} and procs["full7_grip_knee4"].is_alive()
        assert set(full) == {IN_ORDER} and full[IN_ORDER].is_alive()
        assert not set(full) & set(STAGES)
        deadline = time.monotonic() + 30
        while os.getpriority(os.PRIO_PROCESS, full[IN_ORDER].pid) != 19 and time.monotonic() < deadline:
            time.sleep(0.1)  # (the child lowers its own priority as it starts)
        assert os.getpriority(os.PRIO_PROCESS, full[IN_ORDER].pid) == 19
    finally:
        for p in [*procs.values(), *full.values()]:
            p.terminate()
            p.join(10)
    assert _start_prefetches(STAGES, variants, True, None, False) == {}
    assert _start_prefetches(STAGES, variants, False, None, False) == {}
    assert _start_prefetches(STAGES, variants, False, "my_lap.csv", None) == {}  # a lap of the user's: as it comes
