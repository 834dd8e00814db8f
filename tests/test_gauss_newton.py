"""Fused tangent sweeps and the Gauss-Newton Hessian (#41 items 1 and 2): the fused sweep is
every direction's own tangent sweep, the residuals square to the contributions of every
least-squares term, the sweep's Gauss-Newton matrix is ``2 J'J`` of a central-difference
Jacobian of the residuals, the structured secant satisfies its secant equation, and a
Gauss-Newton fit reaches the L-BFGS optimum from perturbed starts."""

from __future__ import annotations

import dataclasses
import functools
import re

import numpy as np
import pytest

from damper_casadi.fit import objectives as ob
from damper_casadi.fit.problem_file import build_problem, load_problem_spec

needs_cc = pytest.mark.needs_cc  # CI has one


@functools.lru_cache(maxsize=None)
def _knee4(integrator: str):
    """full7_knee4 on the quick lap (RK4 with the benchmark's numerics, or the bundled radau2)."""
    spec = load_problem_spec("full7_knee4")
    if integrator == "rk4":
        spec = dataclasses.replace(spec, integrator="rk4", initial_state="rest",
                                   free={k: (lo, min(hi, 3000.0), ini) for k, (lo, hi, ini) in spec.free.items()})
    return dataclasses.replace(build_problem(spec, quick=True), compiled=True)


def _point(tr):
    """The transcription's start as the model's parameter vector, and its start state."""
    p = tr.p_base.copy()
    p[tr.free_idx] = tr.scale * tr.z0
    return p, tr.problem.start_state()


@needs_cc
@pytest.mark.parametrize("integrator", ["rk4", "radau2"])
def test_the_fused_tangent_sweep_is_every_directions_own_tangent_sweep(integrator):
    """One fused pass along the four free parameters and two initial states gives what six
    tangent sweeps give (the same generated arithmetic: to rounding), explicit RK4 and radau2
    by the implicit function theorem alike (six directions: two calls of four per step, the
    second padded, an implicit step's factorisation computed once for both), and agrees with
    central differences of the forward sweep."""
    from damper_casadi.compiled.lap_sweep import DIRECTION_BLOCK, CompiledSweep
    from damper_casadi.fit.transcription import _implicit_sweep_step, _step_function

    prob = _knee4(integrator)
    tr = prob.transcribe()
    bo = prob.bound_objective()
    nf = len(tr.free_idx)
    n = nf + 2
    assert nf <= DIRECTION_BLOCK < n < 2 * DIRECTION_BLOCK
    sw = CompiledSweep(_step_function(prob, bo), f"dc_fused_test_{integrator}", tangent=True,
                       implicit=_implicit_sweep_step(prob, bo), directions=n)
    U = tr.inputs_with_data()[0]
    p, x0 = _point(tr)
    X, S = sw.forward(x0, U, p, tr.h)
    PD, X0D = np.zeros((len(p), n)), np.zeros((sw.nx, n))
    PD[tr.free_idx, np.arange(nf)] = 1.0
    X0D[[1, sw.nx // 2 + 1], [nf, nf + 1]] = 1.0  # a position and a velocity at the start
    XdN, Sd, Cd = sw.tangents(X, U, p, tr.h, X0D, PD, store=True)
    assert XdN.shape == (sw.nx, n) and Sd.shape == (sw.nc, n) and Cd.shape == (sw.nc, n, U.shape[1])
    for j in range(n):
        Xd, sd, cd = sw.tangent(X, U, p, tr.h, X0D[:, j], PD[:, j], store=True)
        np.testing.assert_allclose(XdN[:, j], Xd[:, -1], rtol=1e-12, atol=1e-12 * np.abs(Xd).max())
        np.testing.assert_allclose(Sd[:, j], sd, rtol=1e-12)
        np.testing.assert_allclose(Cd[:, j, :], cd, rtol=1e-12, atol=1e-12 * np.abs(cd).max())
    j = 1
    eps = 1e-4 * abs(p[tr.free_idx[j]])
    Sp = sw.forward(x0, U, p + eps * PD[:, j], tr.h)[1]
    Sm = sw.forward(x0, U, p - eps * PD[:, j], tr.h)[1]
    np.testing.assert_allclose(Sd[:, j], (Sp - Sm) / (2 * eps), rtol=1e-6)
    with pytest.raises(Exception, match="seeds"):
        sw.tangents(X, U, p, tr.h, np.zeros((sw.nx, n + 1)), np.zeros((len(p), n + 1)))


@needs_cc
def test_the_one_block_sweep_on_the_free_parameters_and_its_stage_tangents():
    """The fused sweep the Gauss-Newton fit compiles: one block of the four free parameters
    (its function factorises the step itself) seeded on those parameters only. It gives the
    general sweep's tangents, refuses a seed on another parameter, and its stages' tangents
    are central differences of the forward sweep's stages. The stages predicted from them
    (``Z + ZD d``) start the next forward sweep nearer than the last sweep's stages do: from a
    step of 3 % each step takes one full Newton iteration, where the last stages take two. Run
    beside the forward sweep on a second thread, the fused sweep gives the same numbers."""
    from damper_casadi.compiled import lap_sweep as L
    from damper_casadi.fit.transcription import _implicit_sweep_step, _step_function

    prob = _knee4("radau2")
    tr = dataclasses.replace(prob, hessian="gauss-newton").transcribe()
    bo = prob.bound_objective()
    n = len(tr.free_idx)
    assert L._fused_factorisation(n) and not L._fused_factorisation(n + 2)
    one = tr.sweep.sweep  # the Gauss-Newton fit's own (its outputs: the contributions, then the residuals)
    assert (one.directions, one.seed_rows) == (n, list(tr.free_idx))
    general = L.CompiledSweep(_step_function(prob, bo), "dc_fused_test_radau2", tangent=True,
                              implicit=_implicit_sweep_step(prob, bo), directions=n + 2)
    U = tr.inputs_with_data()[0]
    p, x0 = _point(tr)
    X, _ = one.forward(x0, U, p, tr.h)
    PD = np.zeros((len(p), n))
    PD[tr.free_idx, np.arange(n)] = 1.0
    XdN, Sd, ZD = one.tangents(X, U, p, tr.h, np.zeros((one.nx, n)), PD, stages=True)
    Xg, _ = general.forward(x0, U, p, tr.h)
    XdNg, Sdg = general.tangents(Xg, U, p, tr.h, np.zeros((one.nx, n + 2)), np.hstack([PD, np.zeros((len(p), 2))]))
    np.testing.assert_allclose(Sd[: general.nc], Sdg[:, :n], rtol=1e-11)
    np.testing.assert_allclose(XdN, XdNg[:, :n], rtol=1e-10, atol=1e-11 * np.abs(XdN).max())
    assert ZD.shape == (one.nz, n, U.shape[1])
    j = 2
    eps = 1e-5 * abs(p[tr.free_idx[j]])
    Zp = one.forward(x0, U, p + eps * PD[:, j], tr.h)[0].stages
    Zm = one.forward(x0, U, p - eps * PD[:, j], tr.h)[0].stages
    np.testing.assert_allclose(ZD[:, j, :], (Zp - Zm) / (2 * eps), rtol=1e-5, atol=1e-6 * np.abs(ZD[:, j, :]).max())
    fixed = next(i for i in range(len(p)) if i not in tr.free_idx)
    PD[fixed, 0] = 1.0
    with pytest.raises(Exception, match=r"seed on parameter.*\[" + str(fixed) + r"\]"):
        one.tangents(X, U, p, tr.h, np.zeros((one.nx, n)), PD)
    d = 0.03 * p[tr.free_idx] * np.array([1.0, -1.0, 1.0, -1.0])[:n]
    q = p.copy()
    q[tr.free_idx] += d
    _, S_near = one.forward(x0, U, q, tr.h, near=X)
    from_last = one.last_stage_info["newton_iterations"]
    _, S_pred = one.forward(x0, U, q, tr.h, near=L.predicted_stages(X, ZD, d))
    predicted = one.last_stage_info
    N = U.shape[1]
    assert predicted["unconverged_steps"] == 0 and predicted["max_residual"] <= L.STAGE_TOL
    assert predicted["newton_iterations"] <= 1.2 * N < 1.5 * N <= from_last, (predicted, from_last, N)
    np.testing.assert_allclose(S_pred, S_near, rtol=1e-10)
    # the fused tangent sweep beside the forward sweep on a second thread, each step as soon as
    # the forward has written it: the same numbers as the two one after the other
    PD[fixed, 0] = 0.0
    (Xb, Sb, Cb), both = one.forward_and_tangents(x0, U, q, tr.h, np.zeros((one.nx, n)), PD, store=True, near=X)
    Xs, Ss, Cs = one.forward(x0, U, q, tr.h, store=True, near=X)
    apart = one.tangents(Xs, U, q, tr.h, np.zeros((one.nx, n)), PD, store=True, stages=True)
    np.testing.assert_array_equal(Xb, Xs)
    np.testing.assert_array_equal(Sb, Ss)
    for a, b in zip(both, apart):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(Exception, match="inputs"):  # refused before the second thread starts: no wait
        one.forward_and_tangents(x0, U[:, :-1].T, q, tr.h, np.zeros((one.nx, n)), PD)


@pytest.mark.parametrize("term", [ob.LoadTransfer(), ob.AxleLoadTransfer(), ob.AxleLoadTransfer(axle="rear"),
                                  ob.RoadHolding(), ob.Comfort(), ob.Comfort(weighting="wk"), ob.Travel(),
                                  ob.CallableTerm(fn=lambda y: y["tyre_lf.load"] - y["tyre_rf.load"],
                                                  outputs=("tyre_lf.load", "tyre_rf.load"), name="split")],
                         ids=lambda t: t.label)
def test_every_least_squares_terms_residuals_square_to_its_contribution(term):
    """A least-squares term's residuals are what the Gauss-Newton Hessian is made of: their
    squares sum to the term's per-sample contribution at any state (random ones here)."""
    from test_objectives import problem

    prob = problem(term)
    bo = prob.bound_objective()
    assert bo.gauss_newton and sum(bo.residual_sizes) >= 1
    dyn = prob.dynamics
    rng = np.random.default_rng(3)
    p = dyn.parameter_vector(prob.start_values())
    for _ in range(5):
        x = rng.normal(0.0, 0.05, dyn.nx)
        u = rng.normal(0.0, 3.0, len(dyn.input_names))
        d = bo.data[:, rng.integers(bo.data.shape[1])] if bo.nd else np.zeros(0)
        c = float(np.array(bo.sample(x, u, d, p)[0]).ravel()[0])
        r = np.array(bo.residual(x, u, d, p)).ravel()
        assert c == pytest.approx(float(r @ r), rel=1e-12, abs=1e-300)


def test_terms_that_are_no_sum_of_squares_have_no_gauss_newton():
    """Grip (maximised), VDV (fourth powers) and the travel's smooth peak have no residuals:
    their problems do not take the Gauss-Newton Hessian, and asking for it says why."""
    from test_objectives import problem

    for term in (ob.Grip(), ob.VibrationDose(), ob.Travel(measure="peak")):
        assert not problem(term).bound_objective().gauss_newton, term
    nlp = dataclasses.replace(problem(ob.Grip()), hessian="gauss-newton", compiled=True).transcribe()
    assert nlp.problem.hessian == "limited-memory" and nlp.sweep is not None  # L-BFGS on the compiled sweep
    assert re.fullmatch(r'hessian = "gauss-newton" cannot be used: every objective term .* sum of squares to '
                        r'minimise \(grip is not\); solved with "limited-memory"', nlp.hessian_fallback)
    assert nlp._options()["hessian_fallback"] == nlp.hessian_fallback
    # an RMS maximised: its squares have residuals, but a maximum is no least-squares problem
    spread = ob.CallableTerm(fn=lambda y: y["tyre_lf.load"] - y["tyre_rf.load"], name="spread",
                             outputs=("tyre_lf.load", "tyre_rf.load"), sense_="max")
    assert not problem(spread).bound_objective().gauss_newton
    assert "sum of squares to minimise (spread is not)" in \
        dataclasses.replace(problem(spread), hessian="gauss-newton", compiled=True).transcribe().hessian_fallback


@needs_cc
def test_a_fit_the_gauss_newton_hessian_cannot_serve_is_solved_with_lbfgs_and_says_why():
    """A fit made from a Gauss-Newton problem (the bundled knee4's full-lap Hessian) with
    multiple shooting, the virtual machine or a per-sample constraint of its own (``pareto``'s
    epsilon constraints, ``subject_to``): L-BFGS, and the result says why."""
    gn = dataclasses.replace(_knee4("rk4"), hessian="gauss-newton")
    for change, why in (({"transcription": "multiple_shooting"}, 'it needs transcription = "single_shooting"'),
                        ({"compiled": False}, "it runs the lap as a compiled sweep")):
        nlp = dataclasses.replace(gn, **change).transcribe()
        assert nlp.problem.hessian == "limited-memory" and why in nlp.hessian_fallback, change

    def peak_force(nlp):
        return nlp.output("damper_lf.force"), -300.0, 300.0

    said = []
    res = gn.subject_to(peak_force, "peak front-left damper force").solve(progress=said.append)
    assert res.success, res.status
    assert res.options["hessian"] == "limited-memory" and "hessian_method" not in res.options
    assert "per-sample constraints" in res.options["hessian_fallback"]
    assert said[0] == f"problem 'full7_knee4': {res.options['hessian_fallback']}"
    F = res.trajectory.output("damper_lf.force")[:-1]
    assert np.max(np.abs(F)) <= 300.0 * (1 + 1e-6)


@needs_cc
def test_the_sweeps_gauss_newton_matrix_is_2_jt_j_of_central_differences_and_its_gradient_the_adjoints():
    """At the start of full7_knee4 (radau2): the callback's ``dS`` and ``2 J'J`` (the secant
    off) against central differences of the stored residuals of forward sweeps, and the NLP's
    gradient against the adjoint sweep's (the L-BFGS transcription's)."""
    prob = _knee4("radau2")
    tr = dataclasses.replace(prob, hessian="gauss-newton").transcribe()
    ref = dataclasses.replace(prob, hessian="limited-memory").transcribe()
    cb = tr.sweep
    cb.structured = False
    p, x0 = _point(tr)
    rows = cb.residual_rows[0]

    def residuals(pv):
        cb.states(pv, x0)
        return cb._C[rows].ravel(order="F").copy()

    r0 = residuals(p)
    cols = []
    for i in tr.free_idx:
        e = np.zeros_like(p)
        e[i] = 1e-5 * abs(p[i])
        cols.append((residuals(p + e) - residuals(p - e)) / (2 * e[i]))
    J = np.column_stack(cols)
    Sd, _, G = cb.jacobian(p, x0)
    np.testing.assert_allclose(Sd[0], 2 * J.T @ r0, rtol=1e-6)
    np.testing.assert_allclose(G[0], 2 * J.T @ J, rtol=1e-5, atol=1e-6 * np.abs(G[0]).max())  # (differences: 4e-8)
    st = ref._start()
    pv = ref.parameters(st.x0, st.J0, st.scales)
    np.testing.assert_allclose(np.array(tr.gradient_fn(st.w0, pv)).ravel(), np.array(ref.gradient_fn(st.w0, pv)).ravel(),
                               rtol=1e-9)


def test_the_structured_secant_satisfies_its_secant_equation():
    """NL2SOL's update: symmetric, ``B_new s = y#`` after it, sized down where ``B`` overstates
    the curvature along ``s``, and no update without positive curvature ``s'y``."""
    from damper_casadi.compiled.lap_sweep import secant_update

    rng = np.random.default_rng(5)
    n = 4
    A = rng.normal(size=(n, n))
    B = A @ A.T
    s, ysharp = rng.normal(size=n), rng.normal(size=n)
    y = B @ s + 0.3 * s
    B1 = secant_update(B, s, y, ysharp)
    np.testing.assert_allclose(B1, B1.T, rtol=0, atol=1e-12 * np.abs(B1).max())
    np.testing.assert_allclose(B1 @ s, ysharp, rtol=1e-10, atol=1e-12)
    assert secant_update(B, s, -y, ysharp) is B  # s'y < 0: unchanged


@needs_cc
@pytest.mark.slow
def test_a_gauss_newton_fit_reaches_the_lbfgs_optimum_from_perturbed_starts():
    """full7_knee4 (radau2) with hessian = "gauss-newton" from its start and from starts moved by
    1e-6 and 1e-3: Solve_Succeeded at L-BFGS's optimum (1e-6), the method recorded, every
    Hessian a Gauss-Newton one (no second-order sweep compiled)."""
    from test_convergence import PERTURBATIONS, _perturbed

    base = _knee4("radau2")
    ref = dataclasses.replace(base, hessian="limited-memory").solve()
    assert ref.status == "Solve_Succeeded"
    for rel in PERTURBATIONS:
        res = _perturbed(dataclasses.replace(base, hessian="gauss-newton"), rel).solve()
        assert res.status == "Solve_Succeeded", (rel, res.status, res.iterations)
        assert res.objective == pytest.approx(ref.objective, rel=1e-6), rel
        assert res.options["hessian"] == "gauss-newton" and "Gauss-Newton" in res.options["hessian_method"]
        assert res.calls["nlp_hess_l"] == res.iterations and res.iterations <= 30, (res.calls, res.iterations)
        for k, v in ref.params.items():
            assert res.params[k] == pytest.approx(v, rel=1e-3, abs=1e-2), (rel, k)
