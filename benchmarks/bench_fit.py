"""Benchmark: the four-parameter knee-damper fit (full7_knee4) three ways, in one process.

1. ours: Ipopt with CasADi's exact first derivatives, single shooting (the bundled
   problems' setting) with the RK4 step compiled from the build cache (``ours_vm_s``: the
   same in CasADi's virtual machine; ``ours_multiple_shooting_s``: the multiple-shooting NLP);
2. fd: ``scipy.optimize.least_squares`` (trust-region reflective, the lsqnonlin way) with
   finite-difference Jacobians, driving the same compiled RK4 simulator from the same start
   (``fd_vm_s``: driving the virtual-machine simulator; ``fd_c_loop_s``: driving one compiled
   call per simulation, the whole RK4 loop in C, the fastest simulator we have);
3. numpy: the same least-squares fit driving a plain NumPy right-hand side (SymPy's
   lambdified M and F) under ``scipy.integrate.solve_ivp``. It takes about 10 s per second of
   lap per simulation (RK45 with the lap's step as its largest step), so the whole fit would
   take days: by default one simulation of a 1 s window is timed and scaled to the lap and to
   the finite-difference fit's simulations (``--numpy-fit N`` runs the capped fit itself).

Times are wall-clock seconds on this machine; the ratios are baseline / ours (how many
times faster the NLP is). Objectives are ||dW|| [N] re-simulated with the same RK4
simulator at each method's optimum, so they compare like with like.

    python benchmarks/bench_fit.py --json                 # the 80 s lap (slow)
    python benchmarks/bench_fit.py --duration 10 --json   # a 10 s window of it
    python benchmarks/bench_fit.py --problem full7_knee4 --repeat 3 --json   # a bundled problem on its own numerics

``--problem NAME`` times instead, in one run, the bundled problem as it is (its integrator, lap
and bounds): ours with its own Hessian, ours with the Gauss-Newton Hessian (``hessian =
"gauss-newton"``: the residuals' exact Jacobian by one fused tangent sweep per iterate), and
least squares with finite differences on our own compiled forward sweep of the same step (the
strongest baseline), with iterations, calls and objectives. ``ratio_fd_sweep`` compares like
with like: the baseline's ``least_squares`` from the start to its optimum against our fit from
the start to its optimum (``ours_fit_s``: the start's simulation, which scales the objective,
Ipopt, and a polish of an L-BFGS stop). The rest of our solve (``ours_result_s``: the NLP's
functions made from the build cache, whose counterparts the baseline makes before its clock
starts, and the result the baseline does not compute: the optimum re-simulated with every
output, its check at half the step, its modes) is timed apart, and ``ratio_fd_sweep_whole``
divides by the whole solve. A Gauss-Newton fit runs each point's fused tangent sweep beside its
forward sweep on a second thread (the problem's ``threads``); ``*_one_thread`` is the same fit on
one thread, as the baseline runs (``ratio_fd_sweep_one_thread``). ``--repeat N`` runs every fit N
times in turn and gives each time's median.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def build(duration: float):
    import dataclasses

    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    # the numerics the baselines below implement: RK4, the start at rest and the 3000 N*s/m cap
    # RK4 needs at 5 ms (the bundled problem now uses radau2 with 12 kN*s/m and starts in equilibrium)
    spec = load_problem_spec("full7_knee4")
    spec = dataclasses.replace(spec, integrator="rk4", initial_state="rest",
                               free={k: (lo, min(hi, 3000.0), ini) for k, (lo, hi, ini) in spec.free.items()})
    prob = build_problem(spec)
    if duration < prob.lap.duration:
        import dataclasses

        lap = prob.lap.window(0.0, duration)
        prob = dataclasses.replace(prob, lap=lap, roads=prob.roads.head(lap.n))
    return prob


def ours(prob, transcription=None, compiled=None, result=None, **changes):
    import dataclasses

    if transcription is not None:
        prob = dataclasses.replace(prob, transcription=transcription)
    prob = dataclasses.replace(prob, compiled=compiled, **changes)
    if compiled:
        prob.transcribe()  # the library is compiled once per machine (build cache): not part of a solve
    t = time.perf_counter()
    r = prob.solve()
    if result is not None:
        result.append(r)
    return time.perf_counter() - t, r.objective, r.params, r.status, r.iterations


def cold_compile_s(prob) -> float:
    """Seconds to build the fit's compiled libraries on an empty build cache (a fresh
    machine's first solve), in a temporary cache folder."""
    import dataclasses
    import os
    import tempfile

    old = os.environ.get("DAMPER_CASADI_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["DAMPER_CASADI_CACHE"] = tmp
        try:
            p = dataclasses.replace(prob, compiled=True, transcription="single_shooting")
            t = time.perf_counter()
            p.transcribe()
            p.simulate()
            return time.perf_counter() - t
        finally:
            if old is None:
                os.environ.pop("DAMPER_CASADI_CACHE", None)
            else:
                os.environ["DAMPER_CASADI_CACHE"] = old


def casadi_residuals(prob, compiled=False):
    from damper_casadi.compiled.build import compiled as compile_fn
    from damper_casadi.simulate import drive_inputs, initial_state

    lap, roads = prob.fit_inputs()
    dyn = prob.model.dynamics
    U = drive_inputs(prob.model, lap, roads)
    step, outputs = (compile_fn(dyn.rk4_step, 0), compile_fn(dyn.outputs, 0)) if compiled else \
        (dyn.rk4_step, dyn.outputs)
    sim = step.mapaccum("sim", lap.n - 1)
    outs = outputs.map(lap.n)
    iw = dyn.output_index("dW")
    names = list(dyn.param_names)
    free = [f.name for f in prob.free]
    idx = [names.index(n) for n in free]
    base = dyn.parameter_vector(prob.start_values())
    x0 = initial_state(prob.model, prob.start_values())

    def res(v):
        p = base.copy()
        p[idx] = v
        X = np.column_stack([x0, np.array(sim(x0, U[:-1].T, p, lap.dt))])
        return np.array(outs(X, U.T, p))[iw]

    return res, free


def c_loop_residuals(prob):
    """Residuals from one call of a compiled whole-lap function (the RK4 loop itself in C)."""
    import casadi as ca

    from damper_casadi.compiled.build import build_library
    from damper_casadi.emit.dynamics import SX_OPTIONS
    from damper_casadi.simulate import drive_inputs, initial_state

    lap, roads = prob.fit_inputs()
    dyn = prob.model.dynamics
    U = drive_inputs(prob.model, lap, roads)
    N = lap.n - 1
    iw = dyn.output_index("dW")
    x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", len(dyn.input_names))
    p, h = ca.SX.sym("p", len(dyn.param_names)), ca.SX.sym("h")
    step = ca.Function("dw_step", [x, u, p, h], [dyn.rk4_step(x, u, p, h), dyn.outputs(x, u, p)[iw]], SX_OPTIONS)
    x0m, Um, pm, hm = ca.MX.sym("x0", dyn.nx), ca.MX.sym("U", len(dyn.input_names), N), ca.MX.sym("p", p.numel()), \
        ca.MX.sym("h")
    X, Y = step.mapaccum("lap", N)(x0m, Um, pm, hm)
    lap_fn = ca.Function("dw_lap", [x0m, Um, pm, hm], [X[:, -1], Y])
    lib, _ = build_library([lap_fn], "bench_dw_lap")
    ext = ca.external("dw_lap", str(lib))
    names = list(dyn.param_names)
    free = [f.name for f in prob.free]
    idx = [names.index(n) for n in free]
    base = dyn.parameter_vector(prob.start_values())
    x0 = initial_state(prob.model, prob.start_values())
    Ut = U[:-1].T

    def res(v):
        pv = base.copy()
        pv[idx] = v
        xl, y = ext(x0, Ut, pv, lap.dt)
        last = float(dyn.outputs(xl, U[-1], pv)[iw])
        return np.append(np.array(y).ravel(), last)

    return res, free


def sweep_residuals(prob):
    """Residuals from our own whole-lap C loop (damper_casadi/compiled/lap_sweep.py, the loop the fit
    itself runs): the fastest simulator we have, so the strongest finite-difference baseline."""
    import casadi as ca

    from damper_casadi.compiled.lap_sweep import CompiledSweep
    from damper_casadi.emit.dynamics import SX_OPTIONS
    from damper_casadi.simulate import drive_inputs, initial_state

    lap, roads = prob.fit_inputs()
    dyn = prob.model.dynamics
    U = drive_inputs(prob.model, lap, roads)
    iw = dyn.output_index("dW")
    x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", len(dyn.input_names))
    p, h = ca.SX.sym("p", len(dyn.param_names)), ca.SX.sym("h")
    step = ca.Function("dw_step", [x, u, p, h], [dyn.rk4_step(x, u, p, h), dyn.outputs(x, u, p)[iw]], SX_OPTIONS)
    sweep = CompiledSweep(step, "bench_dw_sweep", adjoint=False)
    names = list(dyn.param_names)
    free = [f.name for f in prob.free]
    idx = [names.index(n) for n in free]
    base = dyn.parameter_vector(prob.start_values())
    x0 = initial_state(prob.model, prob.start_values())
    Ut = np.asfortranarray(U[:-1].T)

    def res(v):
        pv = base.copy()
        pv[idx] = v
        X, _, C = sweep.forward(x0, Ut, pv, lap.dt, store=True)
        return np.append(C.ravel(), float(dyn.outputs(X[:, -1], U[-1], pv)[iw]))

    return res, free


def fd(prob, compiled=False, c_loop=False, sweep=False, profile=None):
    import scipy.optimize

    if sweep:
        res, free = sweep_residuals(prob)
    else:
        res, free = c_loop_residuals(prob) if c_loop else casadi_residuals(prob, compiled)
    spent = [0.0]

    def timed(v):
        t0 = time.perf_counter()
        r = res(v)
        spent[0] += time.perf_counter() - t0
        return r

    v0 = np.array([prob.start_value(f) for f in prob.free])
    lb = np.array([f.lower for f in prob.free])
    ub = np.array([f.upper for f in prob.free])
    t = time.perf_counter()
    out = scipy.optimize.least_squares(timed, v0, bounds=(lb, ub), x_scale=v0, method="trf", jac="2-point")
    wall = time.perf_counter() - t
    sims = out.nfev + len(v0) * (out.njev or 0)  # nfev leaves out the Jacobians' simulations
    if profile is not None:
        profile.update({"wall": wall, "simulations_s": spent[0], "scipy_own_s": wall - spent[0],
                        "jacobians": int(out.njev or 0), "simulations": int(sims)})
    return wall, float(np.linalg.norm(res(out.x))), dict(zip(free, out.x)), out.status, sims


def numpy_simulator(prob):
    """``res(v)``: the load transfer from a plain NumPy right-hand side (SymPy's lambdified M
    and F, ``numpy.linalg.solve``) under ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6)."""
    import scipy.integrate
    import sympy as sp

    from damper_casadi.simulate import drive_inputs, initial_state

    eom = prob.model.eom
    lap, roads = prob.fit_inputs()
    U = drive_inputs(prob.model, lap, roads)
    Mf = sp.lambdify([eom.q, eom.p], eom.M, "numpy")
    Ff = sp.lambdify([eom.q, eom.qd, eom.u, eom.p], eom.F, "numpy")
    dWf = sp.lambdify([eom.q, eom.qd, eom.u, eom.p], eom.output("dW").expr, "numpy")
    names = [s.name for s in eom.p]
    free = [f.name for f in prob.free]
    idx = [names.index(n) for n in free]
    base = eom.parameter_vector(prob.start_values())
    x0 = initial_state(prob.model, prob.start_values())
    n = eom.n
    t_grid = np.asarray(lap.t)

    def res(v):
        p = base.copy()
        p[idx] = v

        def rhs(t, x):
            k = min(int(t / lap.dt + 1e-9), len(U) - 1)
            q, qd = x[:n], x[n:]
            qdd = np.linalg.solve(np.asarray(Mf(q, p), float), np.asarray(Ff(q, qd, U[k], p), float).ravel())
            return np.concatenate([qd, qdd])

        sol = scipy.integrate.solve_ivp(rhs, (t_grid[0], t_grid[-1]), x0, t_eval=t_grid, rtol=1e-6, atol=1e-9,
                                        max_step=lap.dt)
        X = sol.y
        return np.array([float(dWf(X[:n, i], X[n:, i], U[i], p)) for i in range(X.shape[1])])

    return res


def numpy_fit(prob, max_nfev: int):
    """The finite-difference fit on the NumPy simulator, capped at ``max_nfev`` simulations."""
    import scipy.optimize

    res = numpy_simulator(prob)
    free = [f.name for f in prob.free]
    v0 = np.array([prob.start_value(f) for f in prob.free])
    lb = np.array([f.lower for f in prob.free])
    ub = np.array([f.upper for f in prob.free])
    t = time.perf_counter()
    out = scipy.optimize.least_squares(res, v0, bounds=(lb, ub), x_scale=v0, method="trf", jac="2-point",
                                       max_nfev=max(max_nfev // (len(v0) + 1), 1))
    wall = time.perf_counter() - t
    rk4_res, _ = casadi_residuals(prob)
    sims = out.nfev + len(v0) * (out.njev or 0)
    return wall, float(np.linalg.norm(rk4_res(out.x))), dict(zip(free, out.x)), out.status, sims


def numpy_estimate(prob, window: float, sims: int):
    """Seconds the finite-difference fit would take on the NumPy simulator: one simulation of a
    ``window``-second head of the lap, timed, scaled to the lap's length and to ``sims``
    simulations (cost is linear in both). Returns (estimate, one window's seconds)."""
    import dataclasses

    lap = prob.fit_inputs()[0]
    w = min(window, lap.duration)
    short = dataclasses.replace(prob, lap=prob.lap.window(0.0, w), roads=prob.roads.head(prob.lap.window(0.0, w).n))
    res = numpy_simulator(short)
    v0 = np.array([prob.start_value(f) for f in prob.free])
    t = time.perf_counter()
    res(v0)
    one = time.perf_counter() - t
    return one * (lap.duration / w) * sims, one


def problem_residuals(prob):
    """``res(v)`` of a bundled problem with one least-squares term, on its own numerics: the
    per-sample residuals from our own compiled forward sweep of the problem's step (its
    integrator; an implicit step's Newton iterations started from the last simulation's stages,
    as our own fit's are: the strongest finite-difference baseline), and the free parameters' names."""
    import dataclasses

    from damper_casadi.compiled.lap_sweep import CompiledSweep
    from damper_casadi.fit.transcription import _implicit_sweep_step, _step_function

    prob = dataclasses.replace(prob, compiled=True)
    tr = prob.transcribe()
    bo = tr.bound
    if not bo.gauss_newton or len(bo.all) != 1:
        raise SystemExit(f"bench_fit: problem '{prob.name}' is not one least-squares term; the finite-difference "
                         f"baseline (scipy's least_squares) needs one")
    sweep = CompiledSweep(_step_function(prob, bo, residuals=True), "bench_residual_sweep", adjoint=False,
                          implicit=_implicit_sweep_step(prob, bo, residuals=True))
    U = tr.inputs_with_data()[0]
    x0 = prob.start_state()
    rows = list(range(bo.nc, bo.nc + bo.residual_sizes[0]))
    near = [None]

    def res(v):
        p = tr.p_base.copy()
        p[tr.free_idx] = v
        X, _, C = sweep.forward(x0, U, p, tr.h, store=True, near=near[0])
        if sweep.last_stage_info is None or sweep.last_stage_info["max_residual"] <= 1e-10:
            near[0] = X  # the next simulation (a difference, or the next iterate) starts from these stages
        return C[rows].ravel(order="F")

    return res, [f.name for f in prob.free]


def problem_benchmark(name: str, duration: float | None, log, gauss_newton: bool = True, repeat: int = 1) -> dict:
    """``--problem NAME``: the bundled problem on its own numerics, in one process: ours (its
    own Hessian, compiled single shooting), ours with the Gauss-Newton Hessian, and least squares
    with finite differences on our own compiled forward sweep; each optimum's objective by the
    same plain simulation. With ``repeat`` > 1 the three run in turn that many times and every
    time is the median of its runs (this machine's speed drifts by tens of per cent over
    minutes: interleaved, each ratio's two sides see the same drift)."""
    import dataclasses
    import statistics

    import scipy.optimize

    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    prob = build_problem(load_problem_spec(name))
    if duration is not None and duration < prob.lap.duration:
        lap = prob.lap.window(0.0, duration)
        prob = dataclasses.replace(prob, lap=lap, roads=prob.roads.head(lap.n))
    prob = dataclasses.replace(prob, compiled=True, transcription="single_shooting")
    lap = prob.fit_inputs()[0]
    log(f"{name} on {lap.duration:.1f} s ({lap.n} samples at {lap.dt * 1000:.3g} ms), {prob.integrator}, "
        f"{len(prob.free)} free parameters")
    out = {"problem": name, "integrator": prob.integrator, "duration_s": lap.duration, "samples": lap.n,
           "free": len(prob.free), "repeat": repeat}
    methods = [("ours", prob.hessian)] + ([("ours_gn", "gauss-newton")] if gauss_newton and
                                          prob.hessian != "gauss-newton" else [])
    # a Gauss-Newton fit runs each point's fused tangent sweep beside its forward sweep on a
    # second thread (the problem's threads); the baseline's least_squares runs on one: ours on
    # one thread too, for the method alone
    one_thread = "ours_gn" if "ours_gn" in dict(methods) else "ours" if prob.hessian == "gauss-newton" else None
    if one_thread is not None and prob.threads > 1:
        methods.append((f"{one_thread}_one_thread", "gauss-newton"))
    problems = {}
    for key, hess in methods:
        p = problems[key] = dataclasses.replace(prob, hessian=hess, **({"threads": 1} if key.endswith("_one_thread")
                                                                       else {}))
        # its libraries compiled (once per machine) before the clock starts: the NLP's, and the
        # result's (the optimum's simulation, its check at half the step, the modes) by a fit of
        # one iteration
        p.transcribe()
        dataclasses.replace(p, max_iter=1, polish=False).solve()
    res, free = problem_residuals(prob)
    v0 = np.array([prob.start_value(f) for f in prob.free])
    bounds = (np.array([f.lower for f in prob.free]), np.array([f.upper for f in prob.free]))
    runs: dict = {}
    for k in range(repeat):
        for key, hess in methods:
            t = time.perf_counter()
            r = problems[key].solve()
            wall = time.perf_counter() - t
            # the fit itself, as the baseline's clock times it: the start's forward sweep (its
            # scale), Ipopt, and an L-BFGS stop's polish whole (its exact-Hessian NLP built,
            # solved); the rest of the solve (the first NLP's functions built from the build
            # cache, as the baseline's are before its clock, and each solve's result: the start and
            # the optimum simulated with every output, the optimum's check at h/2, its modes) is
            # recorded apart
            tm = r.timings
            fit = wall - tm["post"] - tm.get("first_post", 0.0) - tm.get("first_build", tm["build"])
            runs.setdefault(key, []).append((wall, fit, r))
            log(f"{key:8s}: {wall:7.2f} s (the fit {fit:.2f} s, Ipopt {tm['ipopt']:.2f} s)  {r.objective:.7g}  "
                f"{r.status}, {r.iterations} iterations, hessian {hess}, calls {dict(r.calls)}")
        t = time.perf_counter()
        ls = scipy.optimize.least_squares(res, v0, bounds=bounds, x_scale=v0, method="trf", jac="2-point")
        runs.setdefault("fd", []).append((time.perf_counter() - t, ls))
        log(f"fd sweep: {runs['fd'][-1][0]:7.2f} s  status {ls.status}, {ls.nfev + len(v0) * (ls.njev or 0)} "
            f"simulations, {ls.njev} Jacobians")
    med = statistics.median
    for key, hess in methods:
        r = runs[key][-1][2]
        out.update({f"{key}_s": med(w for w, _, _ in runs[key]), f"{key}_fit_s": med(f for _, f, _ in runs[key]),
                    f"{key}_ipopt_s": med(x.timings["ipopt"] for _, _, x in runs[key]), f"{key}_hessian": hess,
                    f"objective_{key}": r.objective, f"iterations_{key}": r.iterations, f"status_{key}": r.status,
                    f"calls_{key}": dict(r.calls), f"params_{key}": r.params})
        out[f"{key}_result_s"] = out[f"{key}_s"] - out[f"{key}_fit_s"]
    ls = runs["fd"][-1][1]
    wall = med(w for w, _ in runs["fd"])
    params = dict(zip(free, ls.x))
    terms = prob.term_values(params)
    out.update({"fd_sweep_s": wall, "objective_fd_sweep": float(next(iter(terms.values()))),
                "simulations_fd_sweep": int(ls.nfev + len(v0) * (ls.njev or 0)), "jacobians_fd_sweep": int(ls.njev or 0),
                "params_fd_sweep": params})
    for key, suffix in [("ours", "")] + ([("ours_gn", "_gn")] if "ours_gn" in problems else []) + \
            [(k, k[4:]) for k in problems if k.endswith("_one_thread")]:
        out.update({f"ratio_fd_sweep{suffix}": wall / out[f"{key}_fit_s"],
                    f"ratio_fd_sweep{suffix}_ipopt": wall / out[f"{key}_ipopt_s"],
                    f"ratio_fd_sweep{suffix}_whole": wall / out[f"{key}_s"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, help="lap length [s] (default 80; with --problem, the problem's lap)")
    ap.add_argument("--numpy-window", type=float, default=1.0,
                    help="time one NumPy simulation of this many seconds and scale it to the whole fit (default 1)")
    ap.add_argument("--numpy-fit", type=int, metavar="MAX_SIMS",
                    help="instead run the NumPy fit itself, capped at MAX_SIMS simulations (short laps only)")
    ap.add_argument("--skip-numpy", action="store_true")
    ap.add_argument("--skip-multiple-shooting", action="store_true", help="skip timing the multiple-shooting NLP")
    ap.add_argument("--skip-vm", action="store_true", help="skip the virtual-machine variants (ours and fd)")
    ap.add_argument("--profile", action="store_true",
                    help="print where the time goes: functions, Ipopt's own work, Python, compilation (cold cache)")
    ap.add_argument("--two-intervals", action="store_true",
                    help="also time the lap as two multiple-shooting intervals on two threads (both cores)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--problem", metavar="NAME",
                    help="instead: the bundled problem NAME on its own numerics (its integrator and lap): ours, ours "
                         "with the Gauss-Newton Hessian, and least squares with finite differences on our compiled "
                         "forward sweep (needs one least-squares term; --duration cuts its lap)")
    ap.add_argument("--repeat", type=int, default=1, metavar="N",
                    help="with --problem: run the fits N times in turn and give each time's median (default 1)")
    ap.add_argument("--skip-gauss-newton", action="store_true",
                    help="with --problem: leave out the Gauss-Newton fit (its fused tangent library is one more "
                         "compile: about a minute for benchmarks/problems/full7_spline.toml's 20 parameters)")
    a = ap.parse_args(argv)
    log = (lambda m: print(m, file=sys.stderr, flush=True))
    if a.problem:
        if a.repeat < 1:
            ap.error(f"--repeat {a.repeat}: at least 1")
        out = problem_benchmark(a.problem, a.duration, log, gauss_newton=not a.skip_gauss_newton, repeat=a.repeat)
        out = {k: (None if isinstance(v, float) and v != v else v) for k, v in out.items()}
        print(json.dumps(out, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
        return 0
    prob = build(80.0 if a.duration is None else a.duration)
    lap = prob.fit_inputs()[0]
    log(f"full7_knee4 on {lap.duration:.1f} s ({lap.n} samples at {lap.dt * 1000:.3g} ms)")
    compile_s = cold_compile_s(prob) if a.profile else float("nan")
    if a.profile:
        log(f"compilation on an empty build cache (a fresh machine's first solve): {compile_s:.2f} s")
    results = []
    o = ours(prob, "single_shooting", compiled=True, result=results)
    log(f"ours : {o[0]:8.2f} s  ||dW|| {o[1]:.7g} N  {o[3]}, {o[4]} iterations (single shooting, compiled sweeps)")
    if not a.skip_vm:
        ovm = ours(prob, "single_shooting", compiled=False)
        log(f"ours (CasADi VM): {ovm[0]:8.2f} s  ||dW|| {ovm[1]:.7g} N  {ovm[3]}, {ovm[4]} iterations")
    if a.skip_multiple_shooting:
        ms = (float("nan"), float("nan"), {}, None, 0)
    else:
        ms = ours(prob, "multiple_shooting")
        log(f"ours (multiple shooting): {ms[0]:8.2f} s  ||dW|| {ms[1]:.7g} N  {ms[3]}, {ms[4]} iterations")
    f = fd(prob, compiled=True)
    log(f"fd   : {f[0]:8.2f} s  ||dW|| {f[1]:.7g} N  status {f[3]}, {f[4]} simulations (compiled simulator)")
    fc = fd(prob, c_loop=True)
    log(f"fd (whole lap in C): {fc[0]:8.2f} s  ||dW|| {fc[1]:.7g} N  status {fc[3]}, {fc[4]} simulations")
    fd_profile = {}
    fs = fd(prob, sweep=True, profile=fd_profile)
    log(f"fd (our C sweep): {fs[0]:8.2f} s  ||dW|| {fs[1]:.7g} N  status {fs[3]}, {fs[4]} simulations, "
        f"{fd_profile['jacobians']} Jacobians")
    two = (float("nan"), float("nan"), {}, None, 0)
    if a.two_intervals:
        two = ours(prob, "multiple_shooting", compiled=True, steps_per_interval=(lap.n - 1) // 2)
        log(f"ours (two intervals, two threads): {two[0]:8.2f} s  ||dW|| {two[1]:.7g} N  {two[3]}, {two[4]} iterations")
    if a.skip_vm:
        ovm = fvm = (float("nan"), float("nan"), {}, None, 0)
    else:
        fvm = fd(prob, compiled=False)
        log(f"fd (CasADi VM): {fvm[0]:8.2f} s  ||dW|| {fvm[1]:.7g} N  status {fvm[3]}, {fvm[4]} simulations")
    numpy_note = None
    if a.skip_numpy:
        nm = (float("nan"), float("nan"), {}, None, 0)
    elif a.numpy_fit:
        nm = numpy_fit(prob, a.numpy_fit)
        numpy_note = f"the NumPy fit itself, capped at {a.numpy_fit} simulations"
        log(f"numpy: {nm[0]:8.2f} s  ||dW|| {nm[1]:.7g} N  status {nm[3]}, {nm[4]} simulations (cap {a.numpy_fit})")
    else:
        est, one = numpy_estimate(prob, a.numpy_window, f[4])
        nm = (est, float("nan"), {}, None, f[4])
        numpy_note = (f"estimated: one solve_ivp simulation of {min(a.numpy_window, lap.duration):g} s took {one:.2f} s, "
                      f"scaled to the {lap.duration:g} s lap and the finite-difference fit's {f[4]} simulations")
        log(f"numpy: {est:8.1f} s  ({numpy_note})")
    out = {
        "ours_s": o[0], "fd_s": f[0], "numpy_s": nm[0],
        "ratio_fd": f[0] / o[0], "ratio_numpy": nm[0] / o[0],
        "objective_ours": o[1], "objective_fd": f[1], "objective_numpy": nm[1],
        "params_ours": o[2], "params_fd": f[2], "params_numpy": nm[2],
        "iterations_ours": o[4], "simulations_fd": f[4], "simulations_numpy": nm[4],
        "ours_vm_s": ovm[0], "objective_ours_vm": ovm[1], "iterations_ours_vm": ovm[4],
        "fd_c_loop_s": fc[0], "objective_fd_c_loop": fc[1], "ratio_fd_c_loop": fc[0] / o[0],
        "fd_vm_s": fvm[0], "objective_fd_vm": fvm[1], "ratio_fd_vm_over_ours_vm": fvm[0] / ovm[0],
        "ours_multiple_shooting_s": ms[0], "objective_ours_multiple_shooting": ms[1],
        "iterations_ours_multiple_shooting": ms[4],
        "fd_sweep_s": fs[0], "objective_fd_sweep": fs[1], "ratio_fd_sweep": fs[0] / o[0],
        "jacobians_fd_sweep": fd_profile["jacobians"],
        "ours_two_intervals_s": two[0], "objective_ours_two_intervals": two[1], "iterations_ours_two_intervals": two[4],
        "numpy_note": numpy_note,
        "duration_s": lap.duration, "samples": lap.n,
    }
    if a.profile:
        t = results[0].timings
        funcs = sum(v for k, v in t.items() if k.startswith("nlp_"))
        out["profile_ours"] = {
            "solve_s": o[0], "functions_s": funcs, "ipopt_own_s": t["ipopt"] - funcs,
            "python_s": o[0] - t["ipopt"], "setup_s": t["setup"], "post_s": t["post"], "build_s": t["build"],
            **{f"{k}_s": v for k, v in t.items() if k.startswith("nlp_")},
            "calls": dict(results[0].calls), "compile_cold_cache_s": compile_s}
        out["profile_fd_sweep"] = fd_profile
        pr = out["profile_ours"]
        log(f"ours: {pr['solve_s']:.2f} s = functions {funcs:.2f} s ("
            + ", ".join(f"{k[4:]} {v:.2f} s x{results[0].calls.get(k, 0)}" for k, v in t.items() if k.startswith("nlp_"))
            + f") + Ipopt's own {pr['ipopt_own_s']:.2f} s + Python {pr['python_s']:.2f} s (setup {t['setup']:.2f}, "
              f"after the solve {t['post']:.2f}, transcription {t['build']:.2f}); compilation {compile_s:.2f} s apart")
        log(f"fd (our C sweep): {fd_profile['wall']:.2f} s = simulations {fd_profile['simulations_s']:.2f} s "
            f"x{fd_profile['simulations']} + SciPy's own {fd_profile['scipy_own_s']:.2f} s")
    out = {k: (None if isinstance(v, float) and v != v else v) for k, v in out.items()}  # NaN -> null
    print(json.dumps(out, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
