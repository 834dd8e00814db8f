"""Benchmark: an implicit step's derivatives by the implicit function theorem against the same
derivatives through the unrolled Newton iterations, in one process, on an empty build cache.

For each ``step_derivatives`` (``implicit``: every step converged to a stage residual of 1e-12,
derivatives at the stored stages; ``unrolled``: the problem's three frozen iterations,
differentiated through), on the problem's full lap (radau2):

``compile_first_s`` / ``compile_second_s``
    building and compiling the first-order (L-BFGS) and the second-order (exact Hessian) sweep
    library from an empty cache (a private temporary folder);
``instructions``
    the generated functions' sizes (CasADi's operation counts);
``forward_s``, ``adjoint_s``, ``tangent_s``, ``second_order_s``
    one sweep of each over the lap at the problem's start;
``fit``
    the problem solved (L-BFGS, its own setting): status, iterations, objective, Ipopt's time.

Ratios are unrolled / implicit (how many times the implicit way is faster or smaller).

    python benchmarks/bench_implicit.py --json                 # full7_knee6, the 87 s lap
    python benchmarks/bench_implicit.py --duration 20 --no-fit  # a 20 s window, sweeps only
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time

import numpy as np


def measure(prob, mode: str, fit: bool, log) -> dict:
    from damper_casadi.compiled.lap_sweep import CompiledSweep, _implicit_sweep_functions, _unrolled_sweep_functions
    from damper_casadi.fit.transcription import _implicit_sweep_step, _step_function

    prob = dataclasses.replace(prob, step_derivatives=mode, compiled=True)
    bo = prob.bound_objective()
    step = _step_function(prob, bo)
    imp = _implicit_sweep_step(prob, bo)
    sizes = (step.size1_in(0), step.size1_in(1), step.size1_in(2), step.size1_out(1))
    fns = (_implicit_sweep_functions(imp, *sizes, True, True, True) if imp is not None else
           _unrolled_sweep_functions(step, *sizes, True, True, True))
    out = {"instructions": {f.name(): int(f.n_instructions()) for f in fns}}
    t = time.perf_counter()
    CompiledSweep(step, f"bench_{mode}_1", implicit=imp)
    out["compile_first_s"] = time.perf_counter() - t
    log(f"{mode}: first-order library {out['compile_first_s']:.1f} s")
    t = time.perf_counter()
    sw = CompiledSweep(step, f"bench_{mode}_2", second_order=True, implicit=imp)
    out["compile_second_s"] = time.perf_counter() - t
    log(f"{mode}: second-order library {out['compile_second_s']:.1f} s")
    tr = dataclasses.replace(prob, compiled=False).transcribe()  # its inputs and parameters only
    U, _ = tr.inputs_with_data()
    U = U.T if U.shape[0] != sw.nue else U
    x0, p, h = np.asarray(prob.start_state(), float).ravel(), tr.p_base, prob.lap.dt
    pd = np.zeros(sw.np)
    pd[tr.free_idx[0]] = 1.0

    def best_of(fn, n=3):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            r = fn()
            times.append(time.perf_counter() - t0)
        return min(times), r

    out["forward_s"], (X, S) = best_of(lambda: sw.forward(x0, U, p, h))
    if sw.implicit:
        out["stages"] = dict(sw.last_stage_info)
    w, lamN = np.ones(sw.nc), np.zeros(sw.nx)
    out["adjoint_s"], grad = best_of(lambda: sw.adjoint(X, U, p, h, w, lamN))
    out["tangent_s"], (Xd, _) = best_of(lambda: sw.tangent(X, U, p, h, np.zeros(sw.nx), pd))
    out["second_order_s"], _ = best_of(lambda: sw.adjoint_tangent(X, Xd, U, p, h, w, lamN, pd, np.zeros(sw.nc),
                                                                  np.zeros(sw.nx)))
    out["objective_sums"] = [float(v) for v in S]
    out["gradient"] = [float(v) for v in grad[1][tr.free_idx]]
    if fit:
        r = prob.solve()
        out["fit"] = {"status": r.status, "iterations": r.iterations, "objective": r.objective,
                      "params": r.params, "ipopt_s": r.timings["ipopt"], "wall_s": r.wall_s}
        log(f"{mode}: fit {r.status}, {r.iterations} iterations, {r.objective:.9g}, "
            f"Ipopt {r.timings['ipopt']:.1f} s")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="full7_knee6")
    ap.add_argument("--duration", type=float, default=None, help="cut the lap to its first seconds")
    ap.add_argument("--no-fit", action="store_true", help="sweeps only")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    os.environ["DAMPER_CASADI_CACHE"] = tempfile.mkdtemp(prefix="bench_implicit_")  # an empty build cache

    from damper_casadi.studies.batch import ProblemRecipe

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    prob = ProblemRecipe(a.problem, duration=a.duration).build()
    res = {"problem": a.problem, "duration_s": prob.lap.duration, "integrator": prob.integrator}
    for mode in ("implicit", "unrolled"):
        res[mode] = measure(prob, mode, not a.no_fit, log)
    imp, unr = res["implicit"], res["unrolled"]
    res["ratios_unrolled_over_implicit"] = {
        k: unr[k] / imp[k] for k in ("compile_first_s", "compile_second_s", "forward_s", "adjoint_s", "tangent_s",
                                     "second_order_s")}
    res["ratios_unrolled_over_implicit"]["vjp2_instructions"] = \
        unr["instructions"]["sweep_vjp2"] / imp["instructions"]["sweep_vjp2"]
    g_i, g_u = np.array(imp["gradient"]), np.array(unr["gradient"])
    res["gradient_rel_diff"] = float(np.max(np.abs(g_i - g_u)) / np.max(np.abs(g_u)))
    print(json.dumps(res, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in res.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
