"""Benchmark: one right-hand-side evaluation and one whole-lap simulation of the 7DOF car,
three ways, in one process:

1. the generated C (``damper-casadi export-c``), called through ``ctypes``;
2. CasADi's virtual machine (the same CasADi functions, not compiled);
3. a SymPy-lambdified NumPy right-hand side (``M`` and ``F`` lambdified, ``numpy.linalg.solve``)
   in a Python RK4 loop.

Per-call times from Python are dominated by each route's call overhead; the whole-lap
numbers are the cost of the lap itself (RK4, 4 right-hand sides per step, so
``rhs_in_lap_*`` is the cost of one right-hand side inside the loop). Ratios are baseline / C.
Not thread-safe: a CFunction reuses its work arrays between calls.

    python benchmarks/bench_codegen.py --json          # the built-in 87 s lap
    python benchmarks/bench_codegen.py --duration 10   # a 10 s window of it
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="cut the lap to this many seconds")
    ap.add_argument("--calls", type=int, default=20000, help="right-hand-side calls timed per route")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import sympy as sp

    from damper_casadi.catalog import Model
    from damper_casadi.codegen.export import export_c
    from damper_casadi.compiled.clib import CLibrary
    from damper_casadi.fit.problem_file import make_lap, make_roads
    from damper_casadi.simulate import drive_inputs, initial_state

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    model = Model.load("full_car_7dof", damper="knee")
    dyn = model.dynamics
    lap = make_lap("default", 0.005)
    if a.duration is not None and a.duration < lap.duration:
        lap = lap.window(0.0, a.duration)
    roads = make_roads({}, lap, model)
    U = drive_inputs(model, lap, roads)[:-1].T
    N = U.shape[1]
    x0 = initial_state(model)
    p = model.p()
    h = lap.dt
    with tempfile.TemporaryDirectory() as tmp:
        lapfile = Path(tmp) / "lap.csv"
        lap.to_csv(lapfile)
        t = time.perf_counter()
        s = export_c("full_car_7dof", Path(tmp) / "c", options={"damper": "knee"}, lap_file=lapfile)
        log(f"export-c: {time.perf_counter() - t:.1f} s (library {'cached' if s['build']['cache_hit'] else 'built'})")
        clib = CLibrary(Path(tmp) / "c" / s["library"])
        c_rhs, c_sim = clib.function("damper_full_car_7dof_rhs"), clib.function("damper_full_car_7dof_simulate")
        from damper_casadi.codegen.functions import export_parameter_vector

        p_c = export_parameter_vector(model, model.values)  # the export's p: the PARAMETERS order

        # --- one right-hand side, called from Python ------------------------------------
        x = x0 + 1e-3
        u = U[:, N // 2].copy()
        Mf = sp.lambdify([model.eom.q, model.eom.p], model.eom.M, "numpy")
        Ff = sp.lambdify([model.eom.q, model.eom.qd, model.eom.u, model.eom.p], model.eom.F, "numpy")
        n = model.eom.n

        def np_rhs(xv, uv):
            qdd = np.linalg.solve(np.asarray(Mf(xv[:n], p), float), np.asarray(Ff(xv[:n], xv[n:], uv, p), float).ravel())
            return np.concatenate([xv[n:], qdd])

        ref = np.array(dyn.rhs(x, u, p)).ravel()
        np.testing.assert_allclose(c_rhs(x, u, p_c)[0].ravel(), ref, rtol=1e-12)
        np.testing.assert_allclose(np_rhs(x, u), ref, rtol=1e-9, atol=1e-9)
        k = a.calls
        rhs_c = best_of(lambda: [c_rhs(x, u, p_c) for _ in range(k)], 3) / k
        rhs_vm = best_of(lambda: [dyn.rhs(x, u, p) for _ in range(k)], 3) / k
        rhs_np = best_of(lambda: [np_rhs(x, u) for _ in range(k // 10)], 3) / (k // 10)
        log(f"rhs call from Python: C {rhs_c * 1e6:.2f} us, CasADi VM {rhs_vm * 1e6:.2f} us, NumPy {rhs_np * 1e6:.2f} us")

        # --- the whole lap ---------------------------------------------------------------
        sim_vm_fn = dyn.rk4_step.mapaccum("sim", N)
        sim_c = best_of(lambda: c_sim(x0, U, p_c, h), 3)
        sim_vm = best_of(lambda: sim_vm_fn(x0, U, p, h), 3)
        Xc = c_sim(x0, U, p_c, h)[0]
        Xvm = np.array(sim_vm_fn(x0, U, p, h))

        def np_sim():
            xk = x0.copy()
            for j in range(N):
                uj = U[:, j]
                k1 = np_rhs(xk, uj)
                k2 = np_rhs(xk + h / 2 * k1, uj)
                k3 = np_rhs(xk + h / 2 * k2, uj)
                k4 = np_rhs(xk + h * k3, uj)
                xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return xk

        t = time.perf_counter()
        x_np = np_sim()
        sim_np = time.perf_counter() - t
        err_vm = float(np.max(np.abs(Xvm[:, -1] - Xc[:, -1])))
        err_np = float(np.max(np.abs(x_np - Xc[:, -1])))
        log(f"{lap.duration:.1f} s lap ({N} RK4 steps): C {sim_c:.4f} s, CasADi VM {sim_vm:.4f} s, NumPy {sim_np:.2f} s")
    out = {
        "steps": N, "lap_s": lap.duration, "dt_s": h,
        "rhs_call_c_us": rhs_c * 1e6, "rhs_call_casadi_vm_us": rhs_vm * 1e6, "rhs_call_numpy_us": rhs_np * 1e6,
        "rhs_ratio_vm_over_c": rhs_vm / rhs_c, "rhs_ratio_numpy_over_c": rhs_np / rhs_c,
        "lap_c_s": sim_c, "lap_casadi_vm_s": sim_vm, "lap_numpy_s": sim_np,
        "lap_ratio_vm_over_c": sim_vm / sim_c, "lap_ratio_numpy_over_c": sim_np / sim_c,
        "rhs_in_lap_c_us": sim_c / (4 * N) * 1e6, "rhs_in_lap_casadi_vm_us": sim_vm / (4 * N) * 1e6,
        "rhs_in_lap_numpy_us": sim_np / (4 * N) * 1e6,
        "final_state_max_abs_diff_vm": err_vm, "final_state_max_abs_diff_numpy": err_np,
    }
    print(json.dumps(out, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
