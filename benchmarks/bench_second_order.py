"""Benchmark: L-BFGS against the exact Hessian of the reduced problem, per problem size.

Each bundled problem is solved twice on its lap (the full lap unless ``--quick``), both with
the compiled whole-lap sweeps (damper_casadi/compiled/lap_sweep.py): Ipopt with
``hessian_approximation = limited-memory`` (one forward and one adjoint sweep per gradient),
and with the exact Hessian (plus one tangent and one second-order adjoint sweep per free
parameter and iteration). Compilation is done first and reported apart. Printed: seconds,
iterations, Ipopt status and objective of each, and which converged fastest.

(Gauss-Newton is not among them: ``benchmarks/bench_fit.py``'s finite-difference baseline is
a Gauss-Newton trust-region method, and it needs about 49 Jacobians on full7_knee4 where
L-BFGS needs 21 gradients; see the README.)

    python benchmarks/bench_second_order.py --json
    python benchmarks/bench_second_order.py --problems full7_knee4 --quick
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

PROBLEMS = ("full7_linear", "full7_knee4", "full7_knee6", "full7_asym_knee")


def run(name: str, quick: bool, max_iter: int) -> dict:
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    base = build_problem(load_problem_spec(name), quick=quick)
    row = {"problem": name, "free": len(base.free), "samples": base.n_samples, "bundled_hessian": base.hessian}
    for hess in ("limited-memory", "exact"):
        prob = dataclasses.replace(base, hessian=hess, compiled=True, max_iter=max_iter)
        t = time.perf_counter()
        tr = prob.transcribe()  # compiles into the build cache on a cold cache
        row[f"{hess}_prepare_s"] = time.perf_counter() - t
        t = time.perf_counter()
        r = tr.solve()
        row[f"{hess}_s"] = time.perf_counter() - t
        row[f"{hess}_iterations"] = r.iterations
        row[f"{hess}_status"] = r.status
        row[f"{hess}_objective"] = r.objective
    ok = [h for h in ("limited-memory", "exact") if row[f"{h}_status"] == "Solve_Succeeded"]
    row["fastest"] = min(ok, key=lambda h: row[f"{h}_s"]) if ok else None
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default=",".join(PROBLEMS), help="comma-separated bundled problems")
    ap.add_argument("--quick", action="store_true", help="the 1 s lap")
    ap.add_argument("--max-iter", type=int, default=300, help="Ipopt's iteration cap for both (default 300)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = []
    for name in [p.strip() for p in a.problems.split(",") if p.strip()]:
        row = run(name, a.quick, a.max_iter)
        rows.append(row)
        print(f"{name} ({row['free']} free, {row['samples']} samples): L-BFGS {row['limited-memory_s']:.2f} s "
              f"{row['limited-memory_iterations']} it {row['limited-memory_status']}; exact "
              f"{row['exact_s']:.2f} s {row['exact_iterations']} it {row['exact_status']}; fastest {row['fastest']}",
              file=sys.stderr, flush=True)
    print(json.dumps(rows, indent=2) if a.json else "\n".join(str(r) for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
