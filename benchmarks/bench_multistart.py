"""Benchmark: multi-start on every core against one solve, in one process.

Times, on a warm build cache (the compiled libraries are built first and reported apart):

``single_s``
    one solve of the problem from its own start, in this process;
``multistart_s``
    ``--starts`` Sobol starts plus the problem's own start on local worker processes (one per
    core by default), as ``damper-casadi solve PROBLEM --starts N`` runs them;
``serial_s`` (with ``--serial``)
    the same starts one after another in this process, to check that the parallel run finds
    the same best optimum.

``ratio`` is ``multistart_s / single_s``: with ``N + 1`` solves on ``W`` cores, perfect use of
the cores gives about ``(N + 1) / W``.

    python benchmarks/bench_multistart.py --json                     # full7_knee6, full lap
    python benchmarks/bench_multistart.py --problem full7_knee4 --quick --serial
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="full7_knee6")
    ap.add_argument("--starts", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--quick", action="store_true", help="the 1 s lap")
    ap.add_argument("--serial", action="store_true", help="also run the starts serially and compare the optima")
    ap.add_argument("--screen", action="store_true", help="screen the starts (multistart(screen=True)); the serial "
                    "reference with --serial is always every start solved in full")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)

    from damper_casadi.studies.batch import ProblemRecipe
    from damper_casadi.studies.multistart import multistart

    log = (lambda m: print(m, file=sys.stderr, flush=True))
    recipe = ProblemRecipe(a.problem, quick=a.quick)
    t = time.perf_counter()
    prob = recipe.build()
    prob.transcribe()  # compiles into the build cache (once per machine), shared by the workers
    prepare_s = time.perf_counter() - t
    log(f"{a.problem}: {prob.lap.duration:g} s lap, built and compiled (or loaded) in {prepare_s:.1f} s")
    t = time.perf_counter()
    r = prob.solve()
    single_s = time.perf_counter() - t
    log(f"one solve: {single_s:.2f} s, {r.status}, {r.iterations} iterations, objective {r.objective:.8g}")
    workers = a.workers or os.cpu_count() or 1
    t = time.perf_counter()
    ms = multistart(recipe, a.starts, seed=a.seed, backend="processes", workers=workers, progress=log,
                    screen=a.screen)
    multistart_s = time.perf_counter() - t
    best = ms.best
    log(f"multi-start: {multistart_s:.2f} s on {workers} workers, {len(ms.optima)} optima, {ms.failed} failed")
    out = {"problem": a.problem, "duration_s": prob.lap.duration, "single_s": single_s,
           "multistart_s": multistart_s, "starts": a.starts, "workers": workers,
           "ratio": multistart_s / single_s, "perfect_ratio": (a.starts + 1) / workers,
           "prepare_s": prepare_s, "single_iterations": r.iterations,
           "best_objective": best["objective"] if best else None, "best_params": best["params"] if best else None,
           "optima": len(ms.optima), "failed": ms.failed,
           "start_wall_s": [row.get("wall_s") for row in ms.starts], "screen": bool(a.screen),
           "screened_out": sum(1 for row in ms.starts if row.get("screened_into"))}
    if a.serial:
        t = time.perf_counter()
        ser = multistart(recipe, a.starts, seed=a.seed, backend="serial", progress=log)
        out["serial_s"] = time.perf_counter() - t
        sb = ser.best
        out["serial_best_objective"] = sb["objective"] if sb else None
        out["same_best"] = bool(best and sb and abs(best["objective"] - sb["objective"])
                                <= 1e-9 * abs(sb["objective"]))
        out["ratio_serial_over_parallel"] = out["serial_s"] / multistart_s
    print(json.dumps(out, indent=2) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
