"""The optima of the full car under each objective term, on the default car, lap and road.

    python benchmarks/objective_optima.py [--quick] [--json] [--winged] [--iso [--iso-only]]

For every term kind: the four-parameter knee fit (full7_knee4's model, bounds, lap and
road, its objective replaced), and for grip and road holding also the linear dampers
(full7_linear) and the inerters on that term's knee optimum (full7_inerter's free bf, br).
Prints a table (the README's "Objectives" table) and, for each optimum, the value of every
other term there, so the distances between optima are visible. ``--winged`` adds the grip,
road-holding and comfort knee optima of the winged car (``full7_winged_grip_knee4``: the
``fs_winged`` set, downforce in the model and in its lap) beside the unwinged car's. ``--iso`` adds
the knee optima of ISO 2631-1's measures (``comfort`` with ``weighting = "wk"``, the ``vdv``),
their weighting filter integrated with the car; ``--iso-only`` fits those alone. Not a timing
benchmark: the wall times are printed for orientation only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

KINDS = ("load_transfer", "axle_load_transfer", "grip", "road_holding", "comfort", "travel")


def iso_terms() -> tuple:
    """ISO 2631-1's measures at the CG: the Wk-weighted RMS and the vibration dose value."""
    from damper_casadi.fit.objectives import Comfort, VibrationDose

    return (Comfort(weighting="wk"), VibrationDose())


def solve(name: str, term, quick: bool, warm=None, fixed=None, iso: bool = False):
    """The knee fit of problem ``name`` with objective ``term`` (a kind, or a Term), every
    other kind's term (and with ``iso`` ISO 2631-1's) evaluated beside it."""
    from damper_casadi.fit.objectives import TERM_KINDS, Objective
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    spec = load_problem_spec(name)
    prob = build_problem(spec, quick=quick, warm=warm, fixed_extra=fixed)
    term = TERM_KINDS[term]() if isinstance(term, str) else term
    pool = [TERM_KINDS[k]() for k in KINDS] + (list(iso_terms()) if iso else [])
    others = tuple((t, None, None) for t in pool if t.label != term.label)
    prob = dataclasses.replace(prob, objective_terms=Objective((term,)), objective_output=None,
                               term_bounds=others)
    t0 = time.perf_counter()
    r = prob.solve()
    return r, time.perf_counter() - t0, prob


def at_bound(prob, params, rtol=1e-3) -> list[str]:
    out = []
    for f in prob.free:
        v = params[f.name]
        span = f.upper - f.lower
        if abs(v - f.lower) <= rtol * span or abs(v - f.upper) <= rtol * span:
            out.append(f.name)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the 1 s lap")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--winged", action="store_true", help="also the winged car's grip, road-holding and comfort optima")
    ap.add_argument("--iso", action="store_true", help="also the optima of ISO 2631-1's comfort [Wk] and vdv [Wk]")
    ap.add_argument("--iso-only", action="store_true", help="only the optima of ISO 2631-1's measures")
    args = ap.parse_args(argv)
    if args.iso_only:
        return iso_only(args)
    rows = []
    knee = {}
    for kind in KINDS:
        r, wall, prob = solve("full7_knee4", kind, args.quick, iso=args.iso)
        knee[kind] = r
        rows.append(("knee4", kind, r, wall, at_bound(prob, r.params)))
    if args.iso:
        for term in iso_terms():
            r, wall, prob = solve("full7_knee4", term, args.quick, iso=True)
            rows.append(("knee4", term.label, r, wall, at_bound(prob, r.params)))
    for kind in ("grip", "road_holding"):
        r, wall, prob = solve("full7_linear", kind, args.quick)
        rows.append(("linear", kind, r, wall, at_bound(prob, r.params)))
        k = knee[kind]
        fixed = dict(k.params)
        r, wall, prob = solve("full7_inerter", kind, args.quick, fixed=fixed)
        rows.append(("knee4 + inerter", kind, r, wall, at_bound(prob, r.params)))
    winged = []
    if args.winged:
        for kind in ("grip", "road_holding", "comfort"):
            r, wall, prob = solve("full7_winged_grip_knee4", kind, args.quick)
            winged.append(("knee4, winged", kind, r, wall, at_bound(prob, r.params)))
    rows = rows + winged
    out = records(rows)
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return 0
    plain = len(KINDS) + (len(iso_terms()) if args.iso else 0)
    print_table(out, out[:plain], out[len(out) - len(winged):] if winged else [])
    return 0


def iso_only(args) -> int:
    """``--iso-only``: the knee optima of ISO 2631-1's measures, every term at each."""
    rows = []
    for term in iso_terms():
        r, wall, prob = solve("full7_knee4", term, args.quick, iso=True)
        rows.append(("knee4", term.label, r, wall, at_bound(prob, r.params)))
    out = records(rows)
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return 0
    print_table(out, out, [])
    return 0


def records(rows) -> list[dict]:
    """Each fit as a JSON-ready record."""
    out = []
    for law, kind, r, wall, bound in rows:
        modes = r.modes.get("modes", [])
        zeta = [(m["damping_ratio_high_speed"] or 0.0, m["damping_ratio_low_speed"] or 0.0, m["label"]) for m in modes]
        out.append({"law": law, "objective": kind, "status": r.status, "params": r.params,
                    "value": r.objective, "initial": r.initial_objective, "unit": r.objective_unit,
                    "terms": r.terms, "at_bounds": bound, "presses": sorted(k for k, v in r.bound_pressure.items() if v),
                    "zeta_max_low": max((z[1] for z in zeta), default=None),
                    "zeta_max_high": max((z[0] for z in zeta), default=None),
                    "locked": r.mode_notes(), "wall_s": wall})
    return out


def print_table(out, knee, winged) -> None:
    """The optima, their flags, and every term at each knee optimum."""
    print(f"{'dampers':<16} {'objective':<19} {'start':>10} {'optimum':>10} {'unit':<6} {'status':<16} "
          f"{'on bounds':<12} {'presses':<12} {'zeta max lo/hi':<15} parameters")
    for o in out:
        params = ", ".join(f"{k}={v:.0f}" if v > 10 else f"{k}={v:.3g}" for k, v in o["params"].items())
        z = f"{o['zeta_max_low']:.2f}/{o['zeta_max_high']:.2f}" if o["zeta_max_low"] is not None else "-"
        print(f"{o['law']:<16} {o['objective']:<19} {o['initial']:>10.5g} {o['value']:>10.5g} {o['unit']:<6} "
              f"{o['status']:<16} {','.join(o['at_bounds']) or '-':<12} {','.join(o['presses']) or '-':<12} "
              f"{z:<15} {params}")
    print("\nlocked modes (damping ratio past twice critical) and the damped car's flags at each optimum:")
    for o in out:
        for line in o["locked"]:
            print(f"  {o['law']} / {o['objective']}: {line}")
    print("\nevery term at each knee4 optimum (rows: the objective optimised):")
    labels = list(out[0]["terms"])
    print(f"{'optimised':<19} " + " ".join(f"{k:>22}" for k in labels))
    for o in knee:
        print(f"{o['objective']:<19} " + " ".join(f"{o['terms'].get(k, float('nan')):>22.6g}" for k in labels))
    if winged:
        print("\nevery term at each winged knee4 optimum:")
        for o in winged:
            print(f"{o['objective']:<19} " + " ".join(f"{o['terms'].get(k, float('nan')):>22.6g}" for k in labels))


if __name__ == "__main__":
    raise SystemExit(main())
