"""An implicit step differentiated by the implicit function theorem (ImplicitStep and the
compiled sweeps of ``step_derivatives = "implicit"``): the factorisation solves the stage
Jacobian and its transpose, each derivative function agrees with central differences and
with full Newton differentiated through to convergence, and the sweep converges every step
where a sharp knee is crossed inside it."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from damper_casadi.compiled.lap_sweep import STAGE_TOL, _implicit_sweep_functions, _unrolled_sweep_functions
from damper_casadi.emit.integrators import implicit_step
from damper_casadi.fit.problem_file import load_problem
from damper_casadi.fit.transcription import _implicit_sweep_step, _step_function

#: the grip optimum's sharp knees (c1 about 1000 times c2): frozen iterations leave 2e-2 there
SHARP = {"c1f": 9900.0, "c2f": 10.0, "c1r": 1491.0, "c2r": 10.0}


@pytest.fixture(scope="module", params=["radau2", "sdirk2"])
def case(request):
    prob = load_problem("full7_grip_knee4", quick=True)
    prob = dataclasses.replace(prob, integrator=request.param)
    bo = prob.bound_objective()
    step = _step_function(prob, bo)
    sizes = (step.size1_in(0), step.size1_in(1), step.size1_in(2), step.size1_out(1))
    ift = _implicit_sweep_functions(_implicit_sweep_step(prob, bo), *sizes, True, True, True)
    # the reference: six full Newton iterations (converged to rounding) differentiated through
    ref_prob = dataclasses.replace(prob, newton_jacobian="full", newton_iterations=6, step_derivatives="unrolled")
    ref = _unrolled_sweep_functions(_step_function(ref_prob, bo), *sizes, True, True, True)
    return prob, sizes, {f.name(): f for f in ift}, {f.name(): f for f in ref}


def _point(prob, sizes, seed=0):
    """A state of the lap at the sharp-knee values, one step's inputs, the parameters."""
    from damper_casadi.simulate import drive_inputs

    nx, nue, npar, nc = sizes
    vals = {**prob.start_values(), **SHARP}
    tr = prob.simulate(vals)
    lap, roads = prob.fit_inputs()
    U = drive_inputs(prob.model, lap, roads, prob.inputs)
    k = 120
    ue = np.concatenate([U[k], np.asarray(prob.bound_objective().data)[:, k]]) if nue > U.shape[1] else U[k]
    x = np.asarray(tr.x)[k] if np.asarray(tr.x).shape[0] == lap.n else np.asarray(tr.x)[:, k]
    return x, ue, prob.model.dynamics.parameter_vector(vals), lap.dt


def _stages(f, x, ue, p, h):
    """The sweep's converged stages, as its driver finds them."""
    Z, r = (np.array(a).ravel() for a in f["sweep_stage0"](x, ue, p, h))
    for _ in range(12):
        if r[0] <= STAGE_TOL:
            break
        Z, r = (np.array(a).ravel() for a in f["sweep_newton"](x, ue, p, h, Z))
    assert r[0] <= STAGE_TOL
    return Z


def _flat(outs):
    return np.concatenate([np.array(o).ravel() for o in (outs if isinstance(outs, (list, tuple)) else [outs])])


def test_the_factorisation_solves_the_stage_jacobian_and_its_transpose(case):
    prob, _, _, _ = case
    dyn = prob.model.dynamics
    st = implicit_step(dyn, prob.integrator)
    x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", len(dyn.input_names))
    p, h, Z, r = ca.SX.sym("p", len(dyn.param_names)), ca.SX.sym("h"), ca.SX.sym("Z", st.nz), ca.SX.sym("r", st.nz)
    fac = st.factor(x, u, p, h, Z)
    f = ca.Function("f", [x, u, p, h, Z, r], [ca.jacobian(st.residual(x, u, p, h, Z), Z), fac.solve(r),
                                              fac.solve_t(r)])
    rng = np.random.default_rng(1)
    vals = {**prob.start_values(), **SHARP}
    rv = rng.normal(size=st.nz)
    GZ, a, b = (np.array(o) for o in f(rng.normal(size=dyn.nx) * 1e-2, rng.normal(size=len(dyn.input_names)),
                                         dyn.parameter_vector(vals), 0.005, rng.normal(size=st.nz) * 1e-3, rv))
    np.testing.assert_allclose(GZ @ a.ravel(), rv, atol=1e-11)
    np.testing.assert_allclose(GZ.T @ b.ravel(), rv, atol=1e-11)


def test_derivatives_agree_with_central_differences_and_with_newton_differentiated_through(case):
    prob, sizes, f, ref = case
    nx, nue, npar, nc = sizes
    x, ue, p, h = _point(prob, sizes)
    rng = np.random.default_rng(2)
    lam, w, lamd, wd = rng.normal(size=nx), rng.normal(size=nc), rng.normal(size=nx), rng.normal(size=nc)
    xd, pd = rng.normal(size=nx) * 1e-3, rng.normal(size=npar) * 1e-3 * np.abs(p)
    Z = _stages(f, x, ue, p, h)

    def out(xv, pv):
        return _flat(f["sweep_out"](xv, ue, pv, h, _stages(f, xv, ue, pv, h)))

    def vjp(xv, pv, lv, wv):
        return _flat(f["sweep_vjp"](xv, ue, pv, h, lv, wv, _stages(f, xv, ue, pv, h)))

    eps = 1e-5
    jvp = _flat(f["sweep_jvp"](x, ue, p, h, xd, pd, Z))
    cd = (out(x + eps * xd, p + eps * pd) - out(x - eps * xd, p - eps * pd)) / (2 * eps)
    assert np.abs(jvp - cd).max() <= 1e-7 * np.abs(cd).max()
    g = vjp(x, p, lam, w)
    assert g @ np.concatenate([xd, pd]) == pytest.approx(np.concatenate([lam, w]) @ jvp, rel=1e-12)
    second = f["sweep_vjp2"](x, ue, p, h, lam, w, xd, pd, lamd, wd, Z)
    cd2 = (vjp(x + eps * xd, p + eps * pd, lam + eps * lamd, w + eps * wd)
           - vjp(x - eps * xd, p - eps * pd, lam - eps * lamd, w - eps * wd)) / (2 * eps)
    v2 = _flat(second[1:])
    assert np.abs(v2 - cd2).max() <= 1e-6 * np.abs(cd2).max()
    # against today's derivatives, through six full Newton iterations (converged to rounding)
    pairs = [(out(x, p), _flat(ref["sweep_step"](x, ue, p, h))),
             (g, _flat(ref["sweep_vjp"](x, ue, p, h, lam, w))),
             (jvp, _flat(ref["sweep_jvp"](x, ue, p, h, xd, pd))),
             (_flat(second), _flat(ref["sweep_vjp2"](x, ue, p, h, lam, w, xd, pd, lamd, wd)))]
    for a, b in pairs:
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max()


def test_the_implicit_graphs_are_smaller_than_the_unrolled(case):
    """What compiles: each derivative function at the stored stages against the same function
    through the problem's three frozen iterations."""
    prob, sizes, f, _ = case
    bo = prob.bound_objective()
    old = _unrolled_sweep_functions(_step_function(dataclasses.replace(prob, step_derivatives="unrolled"), bo),
                                    *sizes, True, True, True)
    old = {g.name(): g.n_instructions() for g in old}
    assert f["sweep_vjp"].n_instructions() < 0.5 * old["sweep_vjp"]
    assert f["sweep_vjp2"].n_instructions() < 0.4 * old["sweep_vjp2"]


@pytest.mark.needs_cc  # CI has one (.ci/run checks)
def test_the_sweep_converges_every_step_across_sharp_knees():
    """Where the frozen iterations leave a stage residual of 1e-2 (c1 = 9900, c2 = 10 N*s/m),
    the compiled sweep's steps reach the stage tolerance, and its objective is the converged
    simulation's; the unrolled sweep's is not."""
    prob = dataclasses.replace(load_problem("full7_grip_knee4", quick=True), compiled=True, hessian="limited-memory")
    tr = prob.transcribe()
    assert tr.sweep is not None and tr.sweep.sweep.implicit
    vals = {**prob.start_values(), **SHARP}
    pv = prob.model.dynamics.parameter_vector(vals)
    X, S = tr.sweep.states(pv, prob.start_state())
    info = tr.sweep.sweep.last_stage_info
    assert info["unconverged_steps"] == 0 and info["max_residual"] <= STAGE_TOL
    assert info["newton_iterations"] > X.shape[1] - 1  # the frozen iterations alone do not converge here
    ref = prob.simulate(vals)  # full Newton, monitored
    np.testing.assert_allclose(np.asarray(X).T if ref.x.shape[0] == X.shape[1] else X, ref.x, atol=1e-9)


@pytest.mark.needs_cc  # CI has one (.ci/run checks)
def test_a_sweep_started_from_a_nearby_sweeps_stages_lands_where_a_fresh_one_does():
    """The NLP's next evaluation starts each step's Newton iterations from the last sweep's
    stages: the same states and sums as a sweep from the step's own iterations, to the stage
    tolerance, with fewer iterations when the point moved a little; a far point falls back."""
    prob = dataclasses.replace(load_problem("full7_knee4", quick=True), compiled=True)
    sw = prob.transcribe().sweep
    U, h, x0 = sw.U, sw.h, prob.start_state()
    pv = prob.model.dynamics.parameter_vector(prob.start_values())
    X0, _ = sw.sweep.forward(x0, U, pv, h)
    fresh_iterations = sw.sweep.last_stage_info["newton_iterations"]
    for rel in (1e-6, 0.3):
        p2 = pv * (1 + rel)
        Xa, Sa = sw.sweep.forward(x0, U, p2, h, near=X0)
        near = dict(sw.sweep.last_stage_info)
        Xb, Sb = sw.sweep.forward(x0, U, p2, h)
        assert near["unconverged_steps"] == 0
        np.testing.assert_allclose(Xa, Xb, rtol=0, atol=1e-11)
        np.testing.assert_allclose(Sa, Sb, rtol=1e-11)
        if rel < 1e-3:  # one full iteration (and its chord step) a step, where a fresh sweep runs each
            # step's own frozen iterations first and then as many
            assert near["newton_iterations"] <= min(fresh_iterations + 1, U.shape[1])
