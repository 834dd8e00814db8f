"""Integrators: cost per step (compiled C) and accuracy against CVODES, at 2, 5 and 10 ms, at low
and high damping.

    python benchmarks/bench_integrators.py [--json] [--seconds 10]

The 7DOF car (linear dampers, tyre lift-off) on the first ``--seconds`` of the default lap
and road, started in the equilibrium under the lap's first inputs; for each corner damping
(1500 and 12000 N*s/m) and step, each method's relative error in ``||dW||`` and its largest
state error against CVODES at rtol = atol = 1e-10 (on the same zero-order-hold input), and
the cost of one compiled step, as a ratio to RK4's measured in the same run. A method that
diverges is reported as such.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args(argv)

    from damper_casadi.catalog import Model
    from damper_casadi.compiled.build import compiled
    from damper_casadi.emit.integrators import INTEGRATORS, step_function
    from damper_casadi.fit.problem_file import make_lap, make_roads
    from damper_casadi.simulate import simulate, start_state

    model = Model.load("full_car_7dof", damper="linear", inerters=False, tyre_liftoff=True)
    dyn = model.dynamics
    rows = []
    cost = {}
    u = np.zeros(len(dyn.input_names))
    for m in INTEGRATORS:  # cost of one compiled step, best of 5 batches of 2000 calls inside one mapaccum
        f = compiled(step_function(dyn, m), derivatives=0).mapaccum(2000)
        U = np.zeros((len(dyn.input_names), 2000))
        x0 = start_state(model, model.values, np.zeros((1, len(u))), "rest")
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            f(x0, U, model.p(), 0.005)
            best = min(best, time.perf_counter() - t0)
        cost[m] = best / 2000
    for c in (1500.0, 12000.0):
        vals = {"cf": c, "cr": c}
        for dt in (0.002, 0.005, 0.010):
            lap = make_lap("default", dt).window(0.0, args.seconds)
            roads = make_roads({"kind": "iso8608", "class": "B", "seed": 1}, lap, model)
            ref = simulate(model, lap, roads, vals, method="cvodes", initial="equilibrium")
            for m in INTEGRATORS:
                try:
                    tr = simulate(model, lap, roads, vals, method=m, initial="equilibrium", compiled=None)
                    err = abs(tr.norm("dW") - ref.norm("dW")) / ref.norm("dW")
                    xerr = float(np.max(np.abs(tr.x - ref.x)))
                    status = "ok"
                except Exception as e:  # a diverged explicit step
                    err = xerr = float("nan")
                    status = type(e).__name__ + (": diverged" if "diverged" in str(e) else "")
                rows.append({"damping_Ns_m": c, "dt_ms": dt * 1000, "method": m, "rel_err_dW": err,
                             "max_state_err": xerr, "status": status})
    out = {"step_cost_us": {m: v * 1e6 for m, v in cost.items()},
           "step_cost_ratio_to_rk4": {m: v / cost["rk4"] for m, v in cost.items()}, "rows": rows,
           "seconds": args.seconds}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print("compiled step: " + ", ".join(f"{m} {out['step_cost_us'][m]:.2f} us ({out['step_cost_ratio_to_rk4'][m]:.1f}x rk4)"
                                        for m in INTEGRATORS))
    print(f"\n{'damping':>9} {'dt':>6} {'method':<8} {'rel err ||dW||':>15} {'max state err':>14}  status")
    for r in rows:
        print(f"{r['damping_Ns_m']:>9.0f} {r['dt_ms']:>4.0f}ms {r['method']:<8} {r['rel_err_dW']:>15.2e} "
              f"{r['max_state_err']:>14.2e}  {r['status']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
