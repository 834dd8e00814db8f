"""The whole lap and its adjoint as one compiled C call (damper_casadi/compiled/lap_sweep.py):
the same objective, gradient, trajectory and optimum as CasADi's own graph."""

import dataclasses

import numpy as np
import pytest

from damper_casadi.fit.problem_file import build_problem, load_problem_spec

pytestmark = pytest.mark.needs_cc  # CI has one (.ci/run checks)


def _pair(integrator: str):
    """full7_knee4 on a short lap: the compiled whole-lap sweep and CasADi's virtual machine.

    ``radau2``: the compiled sweep iterates every step to convergence and differentiates by the
    implicit function theorem (``step_derivatives = "implicit"``); the virtual machine's graph
    cannot iterate to convergence, so its reference is six full Newton iterations per step
    (converged to rounding on this lap) differentiated through. ``radau2_unrolled``: both take
    the problem's own three frozen iterations, the compiled sweep differentiating through them."""
    spec = load_problem_spec("full7_knee4")
    if integrator == "rk4":
        spec = dataclasses.replace(spec, integrator="rk4", initial_state="rest",
                                   free={k: (lo, min(hi, 3000.0), ini) for k, (lo, hi, ini) in spec.free.items()})
    prob = build_problem(spec, quick=True)
    if integrator == "radau2_unrolled":
        prob = dataclasses.replace(prob, step_derivatives="unrolled")
    vm = dataclasses.replace(prob, compiled=False)
    if integrator == "radau2":
        vm = dataclasses.replace(vm, newton_jacobian="full", newton_iterations=6)
    return dataclasses.replace(prob, compiled=True), vm


@pytest.fixture(scope="module", params=["rk4", "radau2", "radau2_unrolled"])
def pair(request):
    return _pair(request.param)


@pytest.fixture(scope="module")
def rk4_pair():
    """(the tangent sweeps are one driver for every integrator; RK4 keeps the graph's own
    Jacobian, the reference, quick to build)"""
    return _pair("rk4")


def test_the_compiled_sweep_is_used_and_gives_casadis_objective_and_gradient(pair):
    fast, vm = pair
    tf, tv = fast.transcribe(), vm.transcribe()
    assert tf.sweep is not None and tv.sweep is None
    x0 = fast.start_state()
    pval = tf.parameters(x0, 1e8)
    rng = np.random.default_rng(3)
    for _ in range(3):
        z = tf.z0 * rng.uniform(0.6, 1.4, tf.z0.size)
        f_fast, f_vm = float(tf.objective_fn(z, pval)), float(tv.objective_fn(z, pval))
        assert f_fast == pytest.approx(f_vm, rel=1e-12)
        g_fast = np.array(tf.gradient_fn(z, pval)).ravel()
        g_vm = np.array(tv.gradient_fn(z, pval)).ravel()
        np.testing.assert_allclose(g_fast, g_vm, rtol=1e-9, atol=1e-12 * np.abs(g_vm).max())


def test_the_compiled_simulation_equals_the_virtual_machines(pair):
    fast, vm = pair
    vals = {f.name: 0.8 * fast.start_value(f) for f in fast.free}
    a, b = fast.simulate(vals), vm.simulate(vals)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-10, atol=1e-9)


def test_the_compiled_fit_reaches_the_virtual_machines_optimum(pair):
    fast, vm = pair
    rf, rv = fast.solve(), vm.solve()
    assert rf.success and rv.success
    assert rf.options["compiled"] is True
    assert rf.objective == pytest.approx(rv.objective, rel=1e-8)
    for k in rv.params:
        assert rf.params[k] == pytest.approx(rv.params[k], rel=1e-4)


@pytest.mark.slow
def test_epsilon_constraints_get_their_jacobian_from_the_adjoint():
    """A term held within bounds is a constraint on the sweep's sums: its Jacobian comes from
    the compiled adjoint and the fit lands where the virtual machine's does."""
    from damper_casadi.fit.objectives import Comfort

    prob = build_problem(load_problem_spec("full7_grip_knee4"), quick=True)
    comfort = Comfort()
    probe = dataclasses.replace(prob, term_bounds=((comfort, None, None),))
    label = probe.bound_objective().all[-1].label
    cmax = 0.95 * probe.term_values()[label]  # 5 % less body acceleration than at the start
    fast = dataclasses.replace(prob, term_bounds=((comfort, None, cmax),), compiled=True)
    vm = dataclasses.replace(fast, compiled=False)
    assert fast.transcribe().sweep is not None
    rf, rv = fast.solve(), vm.solve()
    assert rf.success and rv.success
    assert rf.terms[label] <= cmax * (1 + 1e-6)
    # two solves to Ipopt's tolerance on a flat optimum: measured 1.0e-6 apart (grip, g)
    assert rf.objective == pytest.approx(rv.objective, rel=1e-5)
    for k in rv.params:
        assert rf.params[k] == pytest.approx(rv.params[k], rel=1e-3)


def test_the_exact_hessian_from_forward_over_adjoint_sweeps_equals_casadis():
    """hessian = "exact": one tangent and one second-order adjoint sweep per free parameter
    (compiled/lap_sweep.py) give CasADi's own Hessian of the reduced problem."""
    import casadi as ca

    spec = load_problem_spec("full7_knee4")
    spec = dataclasses.replace(spec, integrator="rk4", initial_state="rest",
                               free={k: (lo, min(hi, 3000.0), ini) for k, (lo, hi, ini) in spec.free.items()})
    prob = dataclasses.replace(build_problem(spec, quick=True), hessian="exact")
    fast, vm = dataclasses.replace(prob, compiled=True).transcribe(), dataclasses.replace(prob, compiled=False).transcribe()
    assert fast.sweep is not None and fast.sweep.sweep.second_order
    pval = fast.parameters(prob.start_state(), 1e8)
    hess = [ca.Function("H", [t.nlp["x"], t.nlp["p"]], [ca.hessian(t.nlp["f"], t.nlp["x"])[0]]) for t in (fast, vm)]
    z = fast.z0 * np.array([0.8, 1.1, 1.3, 0.9])
    Hf, Hv = (np.array(h(z, pval)) for h in hess)
    np.testing.assert_allclose(Hf, Hv, rtol=1e-8, atol=1e-10 * np.abs(Hv).max())
    np.testing.assert_allclose(Hf, Hf.T, rtol=1e-10, atol=1e-12 * np.abs(Hf).max())
    assert fast.sweep.second_order_calls == z.size  # one direction per free parameter


def test_wheel_travel_constraints_take_their_jacobian_from_tangent_sweeps(rk4_pair):
    """Per-sample constraint outputs (every spring's deflection at every sample) are kept by the
    forward sweep and their Jacobian comes from one tangent sweep per free parameter: the same
    constraints, Jacobian and optimum as CasADi's graph."""
    import casadi as ca

    fast, vm = rk4_pair
    probe = dataclasses.replace(fast, wheel_travel=1.0).transcribe()  # 1 m: only to read the travel
    g_fn = ca.Function("g", [probe.nlp["x"], probe.nlp["p"]], [probe.nlp["g"]])
    g0 = np.array(g_fn(probe.z0, probe.parameters(fast.start_state(), 1e8))).ravel()
    travel0 = g0[-len(probe.travel_names) * probe.N:]  # the travel block comes last
    limit = 0.98 * float(np.max(np.abs(travel0)))  # the start's largest travel about static, a little less
    tf = dataclasses.replace(fast, wheel_travel=limit).transcribe()
    tv = dataclasses.replace(vm, wheel_travel=limit).transcribe()
    assert tf.travel is not None and tv.travel is None
    pval = tf.parameters(fast.start_state(), 1e8)
    z = tf.z0 * 1.1
    jac = [ca.Function("J", [t.nlp["x"], t.nlp["p"]], [t.nlp["g"], ca.jacobian(t.nlp["g"], t.nlp["x"])]) for t in (tf, tv)]
    (gf, Jf), (gv, Jv) = [(np.array(a), np.array(b)) for a, b in (j(z, pval) for j in jac)]
    np.testing.assert_allclose(gf, gv, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Jf, Jv, rtol=1e-8, atol=1e-10 * np.abs(Jv).max())
    rf = dataclasses.replace(fast, wheel_travel=limit).solve()
    rv = dataclasses.replace(vm, wheel_travel=limit).solve()
    assert rf.success and rv.success
    assert rf.objective == pytest.approx(rv.objective, rel=1e-7)


@pytest.mark.slow
def test_the_tangent_sweep_of_radau2_matches_finite_differences_of_its_forward_sweep():
    """radau2's tangent sweep (what per-sample constraints' Jacobians and the exact Hessian
    use; RK4's is checked against CasADi's graph above) against central differences of its own
    forward sweep."""
    from damper_casadi.compiled.lap_sweep import CompiledSweep
    from damper_casadi.fit.transcription import _step_function

    fast, _ = _pair("radau2")
    assert fast.integrator == "radau2"
    tr = fast.transcribe()
    sw = CompiledSweep(_step_function(fast, fast.bound_objective()), "dc_sweep_tangent_check", tangent=True)
    U = tr.inputs_with_data()[0]
    p = tr.p_base.copy()
    p[tr.free_idx] = tr.scale * tr.z0
    x0 = fast.start_state()
    X, S = sw.forward(x0, U, p, tr.h)
    pd = np.zeros_like(p)
    pd[tr.free_idx[0]] = 1.0
    Xd, Sd = sw.tangent(X, U, p, tr.h, np.zeros(sw.nx), pd)
    eps = 1e-4 * abs(p[tr.free_idx[0]])
    Xp, Sp = sw.forward(x0, U, p + eps * pd, tr.h)
    Xm, Sm = sw.forward(x0, U, p - eps * pd, tr.h)
    np.testing.assert_allclose(Sd, (Sp - Sm) / (2 * eps), rtol=1e-6)
    fd = (Xp - Xm) / (2 * eps)
    assert np.max(np.abs(Xd - fd)) <= 1e-6 * np.max(np.abs(fd))


@pytest.mark.needs_cc
def test_fits_of_one_step_graph_share_its_compiled_sweep(monkeypatch):
    """shared_sweep: a second fit of the same model, integrator and objective in the process
    (another start) takes the first one's compiled sweep; another
    integrator is another graph and another sweep; the oldest is dropped past SHARED_SWEEPS."""
    from damper_casadi.compiled import lap_sweep

    base = dataclasses.replace(build_problem(load_problem_spec("half4_linear"), quick=True), compiled=True)
    first = base.transcribe().sweep.sweep
    moved = dataclasses.replace(base, free=base.started_at({f.name: 1.5 * base.start_value(f) for f in base.free}))
    assert moved.transcribe().sweep.sweep is first
    other = dataclasses.replace(base, integrator="rk4" if base.integrator != "rk4" else "radau2")
    second = other.transcribe().sweep.sweep
    assert second is not first
    monkeypatch.setattr(lap_sweep, "SHARED_SWEEPS", 1)
    assert base.transcribe().sweep.sweep is first  # the newest is kept
    assert other.transcribe().sweep.sweep is not second  # the other was dropped: made again
