"""Commands that turn results into deliverables: ``damper-table`` (a dyno table and plots), ``export-c``
(generated C, checked), ``tire-optimum`` (the thesis's objective identification), ``show`` (a
result file again), ``compare`` (results side by side) and ``report`` (a run on one HTML page)."""

from __future__ import annotations

import sys
from pathlib import Path

from damper_casadi.cli.common import (
    _json_text,
    _parse_options,
    _say,
)
from damper_casadi.errors import DamperCasadiError


def _cmd_damper_table(args) -> int:
    from damper_casadi import dyno

    d, curves = dyno.load_curves(args.result)
    speeds = dyno.parse_velocities(args.velocities)
    mr = args.motion_ratio
    head, rows = dyno.table(curves, speeds, args.units, mr)
    asked = args.stroke is not None or args.frequency is not None  # the loop in the text, not only the plot
    stroke = dyno.DYNO_STROKE if args.stroke is None else args.stroke
    frequency = dyno.DYNO_FREQUENCY if args.frequency is None else args.frequency
    loops = dyno.loop_summary(curves, stroke, frequency, mr) if asked or args.plot else None
    if args.out:
        dyno.write_table(curves, speeds, Path(args.out), args.units, mr)
    if args.plot:
        dyno.plot(curves, speeds, args.plot, stroke=stroke, frequency=frequency, motion_ratio=mr,
                  title=f"{d.get('name', '')}: {d.get('status', '')}")
    where = dyno.where(curves, mr)
    if args.json:
        print(_json_text({"result": str(args.result), "problem": d.get("name"), "status": d.get("status"),
                          "where": where, "columns": head, "rows": rows,
                          "dampers": {c.name: {"law": c.law, "dampers": list(c.dampers), "values": c.values}
                                      for c in curves},
                          **({"dyno_loop": loops} if asked else {})}, indent=2))
        return 0
    print(f"damper dyno table of {d.get('name', args.result)} ({d.get('status', '')}), {where}; "
          "bump negative, rebound positive")
    for c in curves:
        print(f"  {c.name}: {c.law}, for {', '.join(c.dampers)}")
    print("  " + "  ".join(f"{h:>16}" for h in head))
    for r in rows:
        print("  " + "  ".join(f"{x:>16.5g}" for x in r))
    if asked:
        print(f"dyno loop: {stroke * 1000:g} mm stroke at {frequency:g} Hz (peak piston speed "
              f"{loops['peak_speed_m_s']:.4g} m/s), {where}")
        for name, lp in loops["dampers"].items():
            print(f"  {name}: peak rebound {lp['peak_rebound_N']:.5g} N, peak bump {lp['peak_bump_N']:.5g} N, "
                  f"{lp['energy_per_cycle_J']:.4g} J per cycle")
    if args.out or args.plot:
        print("wrote " + ", ".join(str(x) for x in (args.out, args.plot) if x))
    return 0


def _sets(args) -> dict | None:
    from damper_casadi.fit.problem_file import parse_sets

    return parse_sets(args.set) or None


def _cmd_export_c(args) -> int:
    from damper_casadi.codegen import export_c

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    summary = export_c(args.model, args.out, params=args.params, problem=args.problem, lap_file=args.lap,
                       options=_parse_options(args.option), fitted=args.fitted, check=args.check, quick=args.quick,
                       progress=say, integrator=args.integrator, target=args.target,
                       sets=_sets(args))
    check = summary.get("check")
    if args.json:
        print(_json_text({"model": summary["model"], "out": summary["out"], "library": str(Path(summary["out"]) / summary["library"]),
                          "header": summary["header"], "functions": [f["name"] for f in summary["functions"]],
                          "cache_hit": summary["build"]["cache_hit"], "wall_s": summary["wall_s"],
                          "check": check}, indent=2))
    else:
        print(f"wrote {summary['out']}/: {summary['sources'][0]}, {summary['header']}, {summary['library']}, "
              "example_main.c (+ example), example_inputs.txt, Makefile, manifest.json"
              + "".join(f", {f}" for f in (summary.get("matlab") or {}).get("files", []))
              + (f", {summary['fmu']['file']} (FMI 2.0, Model Exchange and Co-Simulation)" if summary.get("fmu")
                 else ""))
        for f in summary["functions"]:
            ins = ", ".join(f"{p['name']}[{p['shape'][0]}x{p['shape'][1]}]" for p in f["inputs"])
            outs = ", ".join(f"{p['name']}[{p['shape'][0]}x{p['shape'][1]}]" for p in f["outputs"])
            print(f"  {f['name']}({ins}) -> {outs}")
        if check:
            print("check (relative error against CasADi in process; pass <= 1e-12):")
            for name, r in check.items():
                if name == "reference":
                    if "error" in r:
                        print(f"  {'reference':<20} FAIL  {r['error']}")
                        continue
                    what = f"RMS error {r['max_rel_err']:.1e} of the RMS ({r['worst_state']}) over {r['window_s']:g} s" \
                        if r["finite"] else f"the states are not finite from t = {r['first_non_finite_t_s']:.3f} s"
                    print(f"  {'reference':<20} {'PASS' if r['pass'] else 'FAIL'}  {r['integrator']} simulation "
                          f"against {r['reference']}: {what} (pass <= {r['rtol']:g}, finite over the lap)")
                    print(f"  {'':<20}       PASS there means: the library's simulation stays finite over the lap and "
                          f"its states' RMS error is within {r['rtol'] * 100:g} % of their RMS (it catches a diverging "
                          f"or wrong step, not the last per cent of the step's accuracy; the fit's h/2 check "
                          f"measures that)")
                elif name == "example_main":
                    print(f"  {'example_main':<20} {'PASS' if r['pass'] else 'FAIL'}  final state max abs error "
                          f"{r['max_abs_err']}")
                else:
                    print(f"  {name:<20} {'PASS' if r['pass'] else 'FAIL'}  casadi.external {r['external_rel_err']:.1e}"
                          f"  ctypes {r['ctypes_rel_err']:.1e}")
    if check and not all(r["pass"] for r in check.values()):
        failed = [k for k, r in check.items() if not r["pass"]]
        if "reference" in failed:
            r = check["reference"]
            fix = "export the L-stable step (--integrator radau2) or drive it with a shorter step (--lap)" \
                if r.get("integrator") == "rk4" else \
                f"{r.get('integrator')}'s simplified Newton iterations do not converge at every step here (a knee " \
                "damper with c2 far from c1 crossing its knee inside a step); drive it with a shorter step (--lap)"
            print(f"damper-casadi: error: the exported simulation does not follow the reference (CVODES): {fix}",
                  file=sys.stderr)
        others = [k for k in failed if k != "reference"]
        if others:
            print(f"damper-casadi: error: generated code does not match CasADi: {', '.join(others)}", file=sys.stderr)
        return 1
    return 0


def _cmd_tire_optimum(args) -> int:
    from damper_casadi.fit.tire import plot_tire_objective, tire_optimum

    opt = tire_optimum()
    if args.plot:
        plot_tire_objective(opt, args.plot)
    if args.json:
        print(_json_text(opt.to_dict(), indent=2))
    else:
        print("Objective identification (thesis Eq. 4.10, Figure 4.11), Pacejka '94, Goodyear tyres:")
        print(f"  maximum lateral acceleration {opt.lateral_g:.4f} g")
        print(f"  front slip angle {opt.alpha_f_deg:.2f} deg, rear slip angle {opt.alpha_r_deg:.2f} deg")
        print(f"  load transfer front {opt.dW_front_N:.3g} N, rear {opt.dW_rear_N:.3g} N "
              "(equal tyre loads give the most grip)")
        print(f"  Ipopt: {opt.status}, {opt.iterations} iterations")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def _cmd_show(args) -> int:
    """``show R.json``: a result file's stage table, modes and the spec it was fitted with."""
    from damper_casadi.fit.result import FitResult
    from damper_casadi.pipeline import stage_table
    from damper_casadi.textfile import read_json

    d = read_json(Path(args.result), "result file", DamperCasadiError)
    res = FitResult.from_dict(d, f"result file '{args.result}'")
    if args.json:
        print(_json_text(res.to_dict(), indent=2))
        return 0
    print(f"{res.problem} ({res.model}): {res.status}")
    print(stage_table(res, args.units))
    spec, env = res.spec, res.environment
    if spec:
        step = (res.provenance.get("step") or {})
        print(f"fitted with: model {spec['model']}, parameters {spec['params']}, options {spec['options'] or 'none'}; "
              f"lap {spec['lap_source']}{' (quick)' if spec.get('quick') else ''} at "
              f"{1000 * (step.get('chosen_s') or spec['dt']):.4g} ms{' (chosen)' if spec.get('dt_auto') else ''}, "
              f"{spec['integrator']}, {spec['transcription']}, Hessian {spec['hessian']}; objective "
              f"{res.objective_output} [{res.objective_unit}]; fixed {len(spec['fixed'])} value(s)"
              + (f", --set {', '.join(spec['overrides'])}" if spec.get("overrides") else ""))
    else:
        print("fitted with: (no spec recorded: a result of 0.2 or before, or of a problem built in Python)")
    if env:
        print("solved by: " + ", ".join(f"{k} {v}" for k, v in env.items()))
    return 0


def _cmd_compare(args) -> int:
    """``compare A.json B.json [...]``: parameters, objective terms, modes and spec differences
    side by side; ``--plot``: the damper curves in one figure."""
    from damper_casadi.fit.compare import comparison, format_comparison, load_results, plot_comparison

    results = load_results(args.results)
    c = comparison(results, [str(p) for p in args.results])
    if args.plot:
        plot_comparison(results, [str(p) for p in args.results], Path(args.plot))
    if args.json:
        print(_json_text(c, indent=2))
    else:
        print(format_comparison(c))
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def _cmd_report(args) -> int:
    """``report DIR``: a run's folder as one self-contained HTML page (``run --report``)."""
    from damper_casadi.cli.report import write_report

    print(f"wrote {write_report(args.folder, args.units)}")
    return 0


def add_commands(sub) -> None:
    """Add this family's subcommands to the ``damper-casadi`` parser."""
    sp_rep = sub.add_parser("report", help="a run's --out folder as one self-contained HTML page (report.html): "
                                           "every stage's table, figures, dyno table and provenance")
    sp_rep.add_argument("folder", help="the --out folder of 'damper-casadi run' (its report.json)")
    sp_rep.add_argument("--units", choices=["si", "us"], help="units of the tables' parameters (default SI)")
    sp_rep.set_defaults(func=_cmd_report)
    sp_show = sub.add_parser("show", help="a fit's result file again: its table, modes, and the spec it was fitted "
                                          "with")
    sp_show.add_argument("result", help="a result file (<problem>.json from solve --out or run --out)")
    sp_show.add_argument("--units", choices=["si", "us"], help="units of the table (default SI)")
    sp_show.add_argument("--json", action="store_true", help="print the result as JSON")
    sp_show.set_defaults(func=_cmd_show)
    sp_cmp = sub.add_parser("compare", help="results side by side: parameters, objective terms, modes, what differs "
                                            "in their specs, and their damper curves in one figure")
    sp_cmp.add_argument("results", nargs="+", metavar="RESULT.json", help="two or more result files")
    sp_cmp.add_argument("--plot", metavar="FIG.png", help="write the damper curves of every result in one figure")
    sp_cmp.add_argument("--json", action="store_true", help="print JSON")
    sp_cmp.set_defaults(func=_cmd_compare)
    sp_dt = sub.add_parser("damper-table", help="a fit's damper curves as a dyno table: force at piston velocities, "
                                               "bump and rebound, a force-velocity plot and a dyno loop")
    sp_dt.add_argument("result", help="a fit's result file (<problem>.json from solve --out or run --out)")
    from damper_casadi.dyno import DEFAULT_VELOCITIES

    sp_dt.add_argument("--velocities", default=DEFAULT_VELOCITIES, metavar="LIST UNIT",
                       help=f"piston speeds, one unit for the list (default: '{DEFAULT_VELOCITIES}')")
    sp_dt.add_argument("--units", default="both", choices=["si", "us", "both"], help="table units (default both)")
    sp_dt.add_argument("--motion-ratio", type=float, default=None, metavar="MR",
                       help="damper travel per wheel travel: convert the wheel-rate model's curve to the damper's "
                            "(default: the model's own linkage, motion_ratio = true, else 1: at the wheel)")
    sp_dt.add_argument("--stroke", type=float, metavar="M",
                       help="sinusoidal dyno test: stroke (peak to peak) [m]; its peak forces and energy per cycle "
                            "are printed and drawn with --plot (default 0.025)")
    sp_dt.add_argument("--frequency", type=float, metavar="HZ", help="dyno test frequency [Hz] (default 2)")
    sp_dt.add_argument("--out", metavar="TABLE.csv", help="write the table as CSV")
    sp_dt.add_argument("--plot", metavar="CURVE.png", help="write the force-velocity plot and the dyno loop")
    sp_dt.add_argument("--json", action="store_true", help="print JSON")
    sp_dt.set_defaults(func=_cmd_damper_table)

    sp_ex = sub.add_parser("export-c", help="generated C of a model (and a problem's objective): sources, "
                                            "library, manifest, example")
    sp_ex.add_argument("model", nargs="?", help="a bundled model's name (see 'damper-casadi models') or the path of a model "
                                     ".py file (executed when loaded); optional with --problem, or with --fitted "
                                     "(the result records its model)")
    sp_ex.add_argument("--params", metavar="NAME_OR_PATH", help="parameter set name or TOML path "
                                                                "(default: unm_fsae_2007, or the problem's)")
    sp_ex.add_argument("--problem", metavar="PROBLEM", help="also export this fit's objective and its gradient")
    sp_ex.add_argument("--fitted", metavar="RESULT.json", help="fix the parameters to a fitted result (<stage>.json "
                                                                "of 'solve --out' or 'run --out'; it also gives the "
                                                                "model, set, options, integrator and lap); the "
                                                                "functions then take no p")
    sp_ex.add_argument("--integrator", choices=["rk4", "radau2", "sdirk2"],
                       help="the step of the exported simulation (default: the fit's or problem's, else rk4); "
                            "checked at the exported values, refused where it would diverge")
    sp_ex.add_argument("--option", action="append", metavar="KEY=VALUE", help="model build option, repeatable")
    sp_ex.add_argument("--set", action="append", metavar="NAME=VALUE",
                       help='a parameter value with its unit over the set\'s (or the problem\'s), repeatable, e.g. '
                            '--set chr="800 N*s/m"')
    sp_ex.add_argument("--lap", metavar="LAP.csv", help="the lap the whole-lap simulation is sized for "
                                                        "(default: the built-in lap, or the problem's)")
    sp_ex.add_argument("--quick", action="store_true", help="size the functions for the short lap (the first 1 s at the problem's step)")
    sp_ex.add_argument("--out", required=True, metavar="DIR", help="write the export here")
    sp_ex.add_argument("--check", action="store_true", help="compile, load through casadi.external and ctypes, "
                                                            "compare every function with CasADi and the simulation "
                                                            "with CVODES; exit 1 on mismatch")
    sp_ex.add_argument("--target", choices=["library", "mex", "sfunction", "fmu"], default="library",
                       help="besides the C library: a MATLAB MEX gateway (mex: build.m, example.m), Simulink "
                            "S-functions of the per-step functions (sfunction: build.m; both write "
                            "example_inputs.mat), or an FMI 2.0 FMU of the car for Model Exchange and "
                            "Co-Simulation (fmu: <lib>.fmu) (default: library only)")
    sp_ex.add_argument("--json", action="store_true", help="print JSON")
    sp_ex.set_defaults(func=_cmd_export_c)

    sp_tire = sub.add_parser("tire-optimum", help="objective identification: max lateral g of the Pacejka tyres")
    sp_tire.add_argument("--plot", metavar="FIG.png", help="plot lateral g against load transfer")
    sp_tire.add_argument("--json", action="store_true", help="print JSON")
    sp_tire.set_defaults(func=_cmd_tire_optimum)
