"""``damper-casadi search``: which strut network is best for this car, lap and objective."""

from __future__ import annotations

import sys
from pathlib import Path

from damper_casadi.cli.common import _backend, _backend_arguments, _json_text, _say


def add_commands(sub) -> None:
    sp = sub.add_parser("search", help="topology search: every strut network (and heave element, anti-roll bar) "
                                       "screened on the linear car, the best fitted on the lap, ranked")
    sp.add_argument("search", help="search name (smith_wang_quarter, full7_grip_struts) or a search .toml")
    sp.add_argument("--networks", metavar="LIST", help='comma-separated struts replacing the file\'s, e.g. '
                                                       '"c,c|b,(c|b)-k1"')
    sp.add_argument("--measure", choices=("comfort", "road_holding", "travel"),
                    help="the screen's random-road measure (default: the file's)")
    sp.add_argument("--budget", metavar="C,B,K",
                    help="every strut of at most C dampers, B inerters and K extra springs, replacing the file's "
                         "[networks], e.g. 2,2,2 (609 struts; more than 24 are screened on every core)")
    sp.add_argument("--node-mass", metavar="MASS",
                    help='the strut nodes\' mass replacing the file\'s [search] node_mass, e.g. "0 kg" (ideal '
                         'nodes: the screen reduces them exactly; lap fits need [lap] node_mass)')
    sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                    help='a parameter of the set, with its unit (repeatable), e.g. --set k="40 kN/m"')
    sp.add_argument("--screen-only", action="store_true", help="stop after the linear screen")
    sp.add_argument("--at", action="append", metavar="NAME=VALUE",
                    help='screen at each value of a fixed parameter (repeatable, one point each; implies '
                         '--screen-only): every network\'s value and gain at each, as a table (with --out, '
                         'also DIR/<name>_screen_at.csv and a plot), e.g. --at k="10 kN/m" --at k="40 kN/m"')
    sp.add_argument("--quick", action="store_true", help="the short list's lap fits on the short lap (1 s)")
    sp.add_argument("--lap", metavar="LAP.csv", help="drive the lap fits with this lap")
    sp.add_argument("--out", metavar="DIR", help="output folder (default search_<name>)")
    sp.add_argument("--resume", action="store_true", help="reuse the lap fits already finished in DIR")
    sp.add_argument("--export-c", action="store_true",
                    help="also export the winner as C (DIR/winner_c, as export-c does for any model file)")
    _backend_arguments(sp)
    sp.add_argument("--json", action="store_true", help="print JSON")
    sp.set_defaults(func=_cmd_search)


def _cmd_search(args) -> int:
    from damper_casadi.fit.problem_file import parse_sets
    from damper_casadi.studies.topology_search import CONVERGED, format_report, load_search, run_search, write_outputs

    sets = parse_sets(args.set or [])
    spec = load_search(args.search, networks=args.networks, measure=args.measure, sets=sets,
                       screen_only=args.screen_only or bool(args.at), node_mass=args.node_mass,
                       budget=args.budget)
    out = Path(args.out or f"search_{spec.name}")
    if args.at:
        return _screen_at(args, spec, out)
    backend, address = _backend(args)
    report = run_search(spec, out, backend=backend, workers=args.workers, dask_address=address, quick=args.quick,
                        lap_file=args.lap, resume=args.resume, progress=_say, search_ref=str(spec.path))
    files = write_outputs(spec, report, out)
    if args.export_c and report.get("winner"):
        from damper_casadi.catalog import Model
        from damper_casadi.codegen.export import export_c

        w = report["winner"]
        _say(f"exporting the winner ({w['network']}) as C into {out / 'winner_c'}")
        summary = export_c(Model.load(w["model_file"], params=w["params_file"]), out / "winner_c",
                           quick=args.quick, progress=_say)
        report["winner"]["export"] = summary["out"]
        files.append("winner_c")
    if args.json:
        cands = []
        lap = {r["network"]: r for r in (report["lap"] or {}).get("rows", [])}
        for r in report["screen"]:
            c = {"network": r["network"], "measure": r["measure"], "value": r["value"], "params": r["params"],
                 "status": r["status"], "rank": r["screen_rank"], "gain_pct": r["gain_pct"],
                 "at_bound": r["at_bound"], "modes": r.get("modes", [])}
            c.update({k: r[k] for k in ("in_effect", "bands", "evaluations") if r.get(k)})
            if r["network"] in lap:
                lr = lap[r["network"]]
                c["lap"] = {k: lr.get(k) for k in ("objective_label", "objective_unit", "objective", "status",
                                                   "params", "rank", "gain_pct", "at_bound", "success")}
            cands.append(c)
        print(_json_text({"search": spec.name, "candidates": cands, "bounds": report.get("bounds"),
                          "winner": report.get("winner"), "files": [str(out / f) for f in files]},
                         indent=2, default=str))
    else:
        print(format_report(report))
        print(f"wrote {', '.join(str(out / f) for f in files)}")
        for key, what in (("response_plot_error", "_response.png"), ("spectra_plot_error", "_spectra.png")):
            if report.get(key):
                print(f"not written: {spec.name}{what}: {report[key]}")
    failed = [r for r in (report["lap"] or {}).get("rows", []) if not r.get("success")]
    bad_screen = [r for r in report["screen"] if r["status"] not in CONVERGED]
    if failed or bad_screen:
        what = [f"{r['network']} (lap: {r['status']})" for r in failed] + \
            [f"{r['network']} (screen: {r['status']})" for r in bad_screen]
        print(f"damper-casadi: error: {len(what)} candidate(s) did not converge: {'; '.join(what)}", file=sys.stderr)
        return 1
    return 0


def _screen_at(args, spec, out: Path) -> int:
    """``search --at``: the linear screen of every network at each point, a table and files."""
    import time

    from damper_casadi.catalog import resolve_model
    from damper_casadi.studies.topology_search import (
        CONVERGED,
        SearchError,
        format_screen_at,
        parse_points,
        run_screen_at,
        screen_at_report,
        screen_workers,
        write_screen_at,
    )

    if args.export_c or args.resume or args.quick or args.lap:
        raise SearchError("--at screens only; --export-c, --resume, --quick and --lap belong to the lap fits")
    points = parse_points(spec, args.at)
    src = resolve_model(spec.model)
    units = {k: v.si_unit for k, v in src.parameters.items()}
    t0 = time.perf_counter()
    _say(f"screening {len(spec.candidates())} networks at {len(points)} point(s)")
    backend, _ = _backend(args)
    rows_at = run_screen_at(spec, points, progress=_say, workers=screen_workers(backend, args.workers))
    report = screen_at_report(spec, points, rows_at)
    report["seconds"] = time.perf_counter() - t0
    for row in rows_at:
        for r in row:
            units.update(r.get("units", {}))
    # the table is the answer; files only where --out asks for them
    files = write_screen_at(spec, report, units, out) if args.out else []
    if args.json:
        print(_json_text({**report, "files": [str(out / f) for f in files]}, indent=2, default=str))
    else:
        print(format_screen_at(report, units))
        print(f"screened in {report['seconds']:.1f} s; " + (f"wrote {', '.join(str(out / f) for f in files)}" if files
                                                             else "no files written (--out DIR writes the CSV and "
                                                                  "the plot)"))
    bad = [f"{row['network']} at {p}" for row in report["networks"] for p, c in zip(points, row["at"])
           if c["status"] not in CONVERGED]
    if bad:
        print(f"damper-casadi: error: {len(bad)} screen(s) not optimal: {'; '.join(bad)}", file=sys.stderr)
        return 1
    return 0
