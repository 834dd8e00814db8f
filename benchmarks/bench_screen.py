"""Benchmark: the topology search's linear screen at several static stiffnesses, in one process.

Every strut of Smith and Wang's quarter car with at most one damper, one inerter and one extra
spring (8 networks), multi-started (the search file's 4 Sobol starts and the middle of the
bounds), at six static spring stiffnesses ``k``:

``screen_at_s``
    ``run_screen_at`` (``damper-casadi search smith_wang_quarter --at k=...``): each network's
    model and linear functions built once, every point evaluated with them; the Lyapunov
    equations of these few-state systems solved as one Kronecker-product linear system (one LU
    for the covariance and the adjoint);
``baseline_s``
    one search per stiffness (``--set k=...``, every model built again), each Lyapunov equation
    solved by Bartels-Stewart (``scipy.linalg.solve_continuous_lyapunov``), as before.

``ratio`` is ``baseline_s / screen_at_s``; ``max_rel_diff`` the largest relative difference of
the two's RMS values over every network and point, ``same_ranking`` whether each point ranks the
networks alike. Both are timed after one untimed screen (imports, SymPy's caches).

    python benchmarks/bench_screen.py --json
"""

from __future__ import annotations

import argparse
import time

STIFFNESSES = ("10 kN/m", "20 kN/m", "40 kN/m", "60 kN/m", "80 kN/m", "120 kN/m")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--search", default="smith_wang_quarter")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from damper_casadi.studies import topology_search as ts

    spec = ts.load_search(args.search)
    ts.run_screen(spec)                                   # warm: imports, SymPy caches
    points = ts.parse_points(spec, [f"k={k}" for k in STIFFNESSES])

    t0 = time.perf_counter()
    new = ts.run_screen_at(spec, points)
    screen_at_s = time.perf_counter() - t0

    old = []
    ts.Screen.lyapunov = "schur"
    try:
        t0 = time.perf_counter()
        for k in STIFFNESSES:
            old.append(ts.run_screen(ts.load_search(args.search, sets={"k": k})))
        baseline_s = time.perf_counter() - t0
    finally:
        ts.Screen.lyapunov = "auto"

    diff, same = 0.0, True
    for a, b in zip(new, old):
        same &= [r["network"] for r in a] == [r["network"] for r in b]
        bv = {r["network"]: r["value"] for r in b}
        diff = max(diff, *(abs(r["value"] - bv[r["network"]]) / bv[r["network"]] for r in a))
    out = {"search": args.search, "networks": len(new[0]), "points": len(points), "starts": spec.starts,
           "screen_at_s": round(screen_at_s, 3), "baseline_s": round(baseline_s, 3),
           "ratio": round(baseline_s / screen_at_s, 2), "max_rel_diff": diff, "same_ranking": bool(same)}
    from _report import print_report

    return print_report(out, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
