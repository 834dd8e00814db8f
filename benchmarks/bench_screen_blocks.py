"""Benchmark: the full car's screen by its structure against Bartels-Stewart on the whole, in one process.

Every ``--every``-th strut of a 2-2-2 budget at both axles of ``full7_grip_struts`` (12 values a
candidate, the car with its strut nodes 30-34 states, the two-track road 16), each screened in
full (its multi-start and polish) twice, in turn:

``blocks_s``
    the screen as it runs (``Screen.lyapunov = "auto"``): the road's covariance once, each
    left-right mirror half of the car from its own Schur form
    (:mod:`damper_casadi.studies.screen_blocks`);
``numpy_blocks_s``
    the same by blocks with the compiled evaluation (``compiled/drivers/screen_kernel.c``)
    turned off: the NumPy arithmetic;
``baseline_s``
    the same candidates with the augmented system's Lyapunov equations solved whole by
    Bartels-Stewart from one Schur form (``Screen.lyapunov = "schur"``), as before.

``ratio`` is ``baseline_s / blocks_s`` over the candidates' screens alone (their models and
linear cars are built once, untimed), ``ratio_kernel`` ``numpy_blocks_s / blocks_s`` (what the
C evaluation gains); ``evaluations`` the measure's evaluations of each;
``max_rel_diff`` the largest relative difference of a candidate's RMS value, ``same_ranking``
whether the sampled candidates rank alike. The descents' paths depend on the last digits of the
gradient, so a candidate may end in another local optimum (``moved`` counts those past 1e-6).

    python benchmarks/bench_screen_blocks.py --json
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=20, help="screen every N-th candidate of the 609 (default 20)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import tempfile
    from pathlib import Path

    from damper_casadi.studies import search_screen as ss
    from damper_casadi.studies.search_file import load_search, searches_dir

    text = (searches_dir() / "full7_grip_struts.toml").read_text()
    text = text.replace('places = ["both", "heave_both", "arb_both"]', 'places = ["both"]')
    text = text.replace('problem = "_full7_grip_lap.toml"', f'problem = "{searches_dir() / "_full7_grip_lap.toml"}"')
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "full7_222.toml"
        path.write_text(text)
        spec = load_search(path, budget="2,2,2", screen_only=True)
    linear, values = ss.screen_values(spec)
    cands = [c for c in spec.candidates() if not c.conventional][:: args.every]
    screens = []
    for c in cands:
        model, _ = ss.candidate_model(spec, c, damper="linear", extra_options=linear, values=values)
        bounds = spec.free_of(c, model)
        screens.append((c.label, ss.candidate_screen(spec, c, model, list(bounds), spec.measure, linear, values,
                                                     spec.weighting), bounds))
    # each candidate screened the three ways in turn (this machine's speed drifts by a fifth over a
    # minute: interleaved, the drift falls on all three alike); its blocks built before the clock
    methods = ("auto", "numpy", "schur")
    rows: dict = {m: {} for m in methods}
    times = dict.fromkeys(methods, 0.0)
    for label, sc, bounds in screens:
        sc.evaluate({n: (lo * hi) ** 0.5 if lo > 0 else hi / 2 for n, (lo, hi) in bounds.items()})
        for method in methods:
            sc.lyapunov = "schur" if method == "schur" else "auto"
            kern = None
            if method == "numpy" and sc._blocks is not None:
                kern, sc._blocks._kernel = sc._blocks._kernel, None
            t0 = time.perf_counter()
            rows[method][label] = ss.screen_candidate(sc, bounds, spec.starts)
            times[method] += time.perf_counter() - t0
            if method == "numpy" and sc._blocks is not None:
                sc._blocks._kernel = kern
    out = {m: (rows[m], times[m]) for m in methods}
    new, old = out["auto"][0], out["schur"][0]
    diffs = {k: abs(new[k]["value"] - old[k]["value"]) / old[k]["value"] for k in new}
    rank = (lambda rows: sorted(rows, key=lambda k: rows[k]["value"]))
    res = {"candidates": len(screens), "states": sorted({sc.nx for _, sc, _ in screens}),
           "blocks_s": round(out["auto"][1], 2), "numpy_blocks_s": round(out["numpy"][1], 2),
           "baseline_s": round(out["schur"][1], 2),
           "ratio": round(out["schur"][1] / out["auto"][1], 2),
           "ratio_kernel": round(out["numpy"][1] / out["auto"][1], 2),
           "kernel": sum(1 for _, sc, _ in screens if sc._blocks is not None and sc._blocks._kernel is not None),
           "evaluations_blocks": sum(r["evaluations"] for r in new.values()),
           "evaluations_baseline": sum(r["evaluations"] for r in old.values()),
           "max_rel_diff": max(diffs.values()), "moved": sum(1 for d in diffs.values() if d > 1e-6),
           "same_ranking": rank(new) == rank(old),
           "mirror_used": sum(1 for _, sc, _ in screens if sc._blocks is not None and sc._blocks.mirror is not None)}
    from _report import print_report

    return print_report(res, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
