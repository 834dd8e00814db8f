"""The ``damper-casadi`` command line.

Every subcommand prints a human-readable result, or with ``--json`` a JSON object on
standard output. Bad input gives one line on standard error and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from damper_casadi import __version__
from damper_casadi.errors import DamperCasadiError

EXIT_BAD_INPUT = 2


def _finite(obj):
    """NaN and infinities as null (JSON has no NaN: a script's parser would choke on it)."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return _finite(obj.tolist())
    return obj


def _json_text(obj, **kw) -> str:
    """``json.dumps`` of ``obj`` with non-finite numbers as null: always valid JSON."""
    kw.pop("default", None)
    return json.dumps(_finite(obj), allow_nan=False, default=lambda o: _finite(float(o)) if isinstance(o, (int, float))
                      else str(o), **kw)


def _model_info(src) -> dict:
    top = src.make_topology()
    return {
        "name": src.name,
        "source": str(src.path) if src.path else "bundled",
        "description": src.description,
        "coordinates": [c.name for c in top.coordinates],
        "inputs": [{"name": i.name, "unit": i.unit, "description": i.description} for i in top.inputs],
        "outputs": [o for o in _output_names(top)],
        "options": dict(src.options()),
        "parameters": [{"name": k, "kind": v.kind, "unit": v.si_unit, "bound": v.bound, "description": v.description}
                       for k, v in src.parameters.items()],
    }


def _output_names(top) -> list[str]:
    from damper_casadi.symbolic import derive

    return list(derive(top).output_names)


def _cmd_models(args) -> int:
    from damper_casadi import catalog

    if args.model:
        src = catalog.resolve_model(args.model)
        info = _model_info(src)
        if args.json:
            print(_json_text(info, indent=2))
            return 0
        print(f"Model {info['name']} ({info['source']})")
        if info["description"]:
            print(f"  {info['description']}")
        print(f"  coordinates: {', '.join(info['coordinates'])}")
        print("  inputs:      " + ", ".join(f"{i['name']} [{i['unit']}]" if i["unit"] else i["name"]
                                            for i in info["inputs"]))
        print(f"  options:     {', '.join(f'{k}={v!r}' for k, v in info['options'].items()) or 'none'}")
        print(f"  outputs:     {', '.join(info['outputs'])}")
        print("  parameters:")
        for prm in info["parameters"]:
            print(f"    {prm['name']:<14} {prm['kind']:<13} [{prm['unit']}]  {prm['description']}"
                  + ("" if prm["bound"] == "any" else f" ({prm['bound']})"))
        return 0
    from damper_casadi.nlp.problems import load_problem_spec, problem_names

    models = []
    for name in catalog.model_names():
        src = catalog.resolve_model(name)
        top = src.make_topology()
        models.append(
            {
                "name": name,
                "description": src.description,
                "coordinates": [c.name for c in top.coordinates],
                "inputs": [i.name for i in top.inputs],
                "options": dict(src.options()),
            }
        )
    sets = []
    for s in catalog.parameter_set_names():
        import tomllib

        meta = tomllib.loads(catalog.parameter_set_path(s).read_text()).get("set", {})
        sets.append(
            {
                "name": s,
                "convention": meta.get("convention", "si"),
                "description": meta.get("description", ""),
                "path": str(catalog.parameter_set_path(s)),
            }
        )
    problems = []
    for n in problem_names():
        spec = load_problem_spec(n)
        problems.append({"name": n, "model": spec.model, "free": list(spec.free), "description": spec.description})
    if args.json:
        print(_json_text({"models": models, "parameter_sets": sets, "default_parameter_set": catalog.DEFAULT_PARAMS,
                          "problems": problems}, indent=2))
        return 0
    print("Models (or a model file of your own: damper-casadi models my_car.py):")
    for m in models:
        print(f"  {m['name']:<18} {m['description']}")
        print(f"  {'':<18} coordinates: {', '.join(m['coordinates'])}")
        print(f"  {'':<18} inputs: {', '.join(m['inputs'])}")
        print(f"  {'':<18} options: {', '.join(f'{k}={v!r}' for k, v in m['options'].items())}")
    print("\nParameter sets (--params NAME, or a path to your own TOML):")
    for s in sets:
        default = "  (default)" if s["name"] == catalog.DEFAULT_PARAMS else ""
        print(f"  {s['name']:<18} [{s['convention']}] {s['description']}{default}")
    print("\nProblems (damper-casadi solve NAME, or a path to your own TOML):")
    for pr in problems:
        print(f"  {pr['name']:<22} {pr['model']:<16} free: {', '.join(pr['free'])}")
        if pr["description"]:
            print(f"  {'':<22} {pr['description']}")
    return 0


def _parse_options(pairs: list[str] | None) -> dict:
    """``--option key=value`` pairs; true/false become booleans."""
    opts: dict = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise DamperCasadiError(f"--option {pair!r}: expected KEY=VALUE, e.g. damper=knee or inerters=false")
        k, v = pair.split("=", 1)
        low = v.strip().lower()
        opts[k.strip()] = True if low == "true" else False if low == "false" else v.strip()
    return opts


def _cmd_modes(args) -> int:
    model = _model_from_args(args)
    result = model.modes()
    if args.json:
        out = {
            "model": model.name, "model_source": str(model.source.path or model.name),
            "params": model.parameters.name,
            "convention": model.parameters.convention,
            "units_consistent": model.parameters.is_si,
            "options": model.options,
            "coordinates": [c.name for c in model.topology.coordinates],
            "modes": result.to_list(),
        }
        print(_json_text(out, indent=2))
        return 0
    print(f"Undamped modes of {model.name} with parameter set '{model.parameters.name}' "
          f"({model.parameters.convention}):")
    print(result.format_table())
    return 0


def _print_lap_summary(lap, extra: dict | None = None) -> None:
    s = lap.summary()
    print(f"Lap '{s['name']}'")
    print(f"  duration      {s['duration_s']:10.3f} s   ({s['samples']} samples, dt {s['dt_s'] * 1000:.4g} ms)")
    if lap.lap_time is not None:
        print(f"  lap time      {s['lap_time_s']:10.3f} s")
    print(f"  distance      {s['distance_m']:10.1f} m")
    print(f"  speed         {s['mean_speed_m_s'] * 3.6:10.1f} km/h mean, {s['max_speed_m_s'] * 3.6:.1f} km/h max")
    print(f"  lateral       {s['max_ay_g']:10.3f} g max |a_y|")
    print(f"  longitudinal  {s['max_ax_g']:10.3f} g max, {s['min_ax_g']:.3f} g min")
    for k, v in (extra or {}).items():
        print(f"  {k:<13} {v}")


def _lap_outputs(args, lap, car=None, extra=None) -> int:
    from damper_casadi.plotting import plot_lap

    if getattr(args, "out", None):
        lap.to_csv(args.out)
    if getattr(args, "plot", None):
        plot_lap(lap, args.plot, car=car)
    if args.json:
        out = lap.summary()
        out.update(extra or {})
        if getattr(args, "out", None):
            out["out"] = str(args.out)
        if getattr(args, "plot", None):
            out["plot"] = str(args.plot)
        print(_json_text(out, indent=2))
    else:
        _print_lap_summary(lap, extra)
        if getattr(args, "out", None):
            print(f"wrote {args.out}")
        if getattr(args, "plot", None):
            print(f"wrote {args.plot}")
    return 0


def _cmd_lap_from_track(args) -> int:
    from damper_casadi.inputs.lapsim import DEFAULT_DURATION, CarLimits, simulate_lap
    from damper_casadi.inputs.tracks import load_track

    car = CarLimits(
        mass=args.mass, ay_max_g=args.ay_max, ax_traction_g=args.ax_traction, ax_brake_g=args.ax_brake,
        power_w=args.power * 1000.0, cda_m2=args.cda, v_max=args.v_max / 3.6,
    )
    track = load_track(args.track)
    laps = args.laps
    if laps is None:
        if track.closed:
            one = simulate_lap(track, car=car, laps=1, dt=args.dt)
            laps = max(1, int(round(DEFAULT_DURATION / one.lap_time)))
        else:
            laps = 1
    res = simulate_lap(track, car=car, laps=laps, dt=args.dt)
    extra = {
        "track": track.name,
        "closed": track.closed,
        "laps": laps,
        "track_length_m": float(res.lap.meta["track_length_m"]),
        "max_ellipse_usage": float(res.ellipse_usage().max()),
    }
    return _lap_outputs(args, res.lap, car=car, extra=extra)


def _cmd_lap_import(args) -> int:
    from damper_casadi.inputs.telemetry import import_log, parse_column_map

    if args.preset is None and args.map is None:
        raise DamperCasadiError("lap import: give --preset openlap or --map CHANNEL=COLUMN:UNIT,...")
    cols = parse_column_map(args.map) if args.map else None
    res = import_log(
        args.log, columns=cols, preset=args.preset, rate_hz=args.rate, dt=args.dt,
        lowpass_hz=args.lowpass, scale_to_g=args.scale_g,
    )
    extra = {"derived": list(res.derived)}
    if res.yaw_rate is not None:
        import numpy as np

        m = res.lap.speed > 5.0
        if m.sum() > 10:
            vr = res.lap.speed[m] * res.yaw_rate[m]
            extra["ay_vs_speed_x_yaw_rate"] = {
                "correlation": float(np.corrcoef(vr, res.lap.ay[m])[0, 1]),
                "rms_difference_g": float(np.sqrt(np.mean((vr - res.lap.ay[m]) ** 2)) / 9.80665),
            }
    return _lap_outputs(args, res.lap, extra=extra)


def _cmd_lap_show(args) -> int:
    from damper_casadi.inputs.lap import Lap

    return _lap_outputs(args, Lap.from_csv(args.lap))


def _cmd_tire_optimum(args) -> int:
    from damper_casadi.nlp.tire import plot_tire_objective, tire_optimum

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


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _backend(args) -> tuple[str, str | None]:
    if getattr(args, "dask", None):
        return "dask", args.dask
    return ("serial" if getattr(args, "serial", False) else "processes"), None


def _cmd_pareto(args) -> int:
    from damper_casadi.nlp.pareto import ParetoSpec, run_pareto

    objectives = tuple(x.strip() for x in args.objectives.split(",") if x.strip())
    spec = ParetoSpec(str(args.problem), objectives, points=args.points, quick=args.quick, lap_file=args.lap)
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    backend, address = _backend(args)
    out = args.out or f"pareto_{Path(str(args.problem)).stem}"
    summary = run_pareto(spec, out, backend=backend, workers=args.workers, dask_address=address,
                         resume=args.resume, progress=say)
    if args.json:
        print(_json_text(summary, indent=2, default=float))
    else:
        la, lb = summary["labels"]
        ua, ub = summary["units"]
        print(f"pareto front: {summary['converged']}/{summary['points']} points converged, "
              f"{summary['non_dominated']} non-dominated; wrote "
              f"{', '.join(str(Path(out) / f) for f in summary['files'])}")
        print(f"  {'point':>5}  {la + ' [' + ua + ']':>22}  {lb + ' [' + ub + ']':>24}  status")
        for r in summary["rows"]:
            mark = f"  (the design of point {r['duplicate_of']})" if r.get("duplicate_of") is not None else \
                "  (dominated)" if r["dominated"] else ""
            print(f"  {r['point']:>5}  {r[la]:>22.6g}  {r[lb]:>24.6g}  {r['status']}{mark}")
    bad = summary["points"] - summary["converged"]
    if bad:
        print(f"damper-casadi: error: {bad} of {summary['points']} points failed; see the status column, then "
              "re-run with --resume", file=sys.stderr)
        return 1
    return 0


def _cmd_damper_table(args) -> int:
    from damper_casadi.nlp import dyno

    d, curves = dyno.load_curves(args.result)
    speeds = dyno.parse_velocities(args.velocities)
    mr = args.motion_ratio
    head, rows = dyno.table(curves, speeds, args.units, mr)
    if args.out:
        dyno.write_table(curves, speeds, Path(args.out), args.units, mr)
    if args.plot:
        dyno.plot(curves, speeds, args.plot, stroke=args.stroke, frequency=args.frequency, motion_ratio=mr,
                  title=f"{d.get('name', '')}: {d.get('status', '')}")
    where = f"at the damper (motion ratio {mr:g})" if mr != 1 else "at the wheel (a wheel-rate model)"
    if args.json:
        print(_json_text({"result": str(args.result), "problem": d.get("name"), "status": d.get("status"),
                          "where": where, "columns": head, "rows": rows,
                          "dampers": {c.name: {"law": c.law, "dampers": list(c.dampers), "values": c.values}
                                      for c in curves}}, indent=2))
        return 0
    print(f"damper dyno table of {d.get('name', args.result)} ({d.get('status', '')}), {where}; "
          "bump negative, rebound positive")
    for c in curves:
        print(f"  {c.name}: {c.law}, for {', '.join(c.dampers)}")
    print("  " + "  ".join(f"{h:>16}" for h in head))
    for r in rows:
        print("  " + "  ".join(f"{x:>16.5g}" for x in r))
    if args.out or args.plot:
        print("wrote " + ", ".join(str(x) for x in (args.out, args.plot) if x))
    return 0


def _cmd_multistart(args) -> int:
    from damper_casadi.nlp.batch import ProblemRecipe
    from damper_casadi.nlp.multistart import multistart

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    recipe = ProblemRecipe(str(args.problem), lap_file=args.lap, quick=args.quick)
    backend, address = _backend(args)
    say(f"{args.problem}: {args.starts} Sobol starts (seed {args.seed}) and the problem's own start, on {backend}"
        + (f" ({address})" if address else ""))
    res = multistart(recipe, args.starts, seed=args.seed, backend=backend, workers=args.workers,
                     dask_address=address, progress=say)
    d = res.to_dict()
    if args.out:
        from damper_casadi.inputs.lap import write_atomic

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / f"{res.problem}_multistart.json", json.dumps(d, indent=2))
    if args.json:
        print(_json_text(d, indent=2))
    else:
        print(res.format_table())
    if res.best is None:
        print(f"damper-casadi: error: {res.problem}: no start converged", file=sys.stderr)
        return 1
    return 0


def _cmd_sweep(args) -> int:
    from damper_casadi.nlp.batch import row_objective
    from damper_casadi.nlp.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    backend, address = _backend(args)
    out = args.out or f"sweep_{spec.name}"
    summary = run_sweep(spec, out, backend=backend, workers=args.workers, dask_address=address, resume=args.resume,
                        progress=say)
    if args.json:
        print(_json_text(summary, indent=2, default=str))
    else:
        print(f"sweep {spec.name}: {summary['succeeded']}/{summary['points']} points solved; wrote "
              f"{', '.join(str(Path(out) / f) for f in summary['files'])}")
        for r in summary["rows"]:
            inputs = ", ".join(f"{k}={r[k]:.5g}" if isinstance(r[k], float) else f"{k}={r[k]}"
                               for k in list(r)[1:1 + len(spec.dimensions)])
            print(f"  {r['point']:>3}  {inputs:<40} {r['status']:<18} {row_objective(r)}")
    if summary["failed"]:
        print(f"damper-casadi: error: {summary['failed']} of {summary['points']} points failed or are missing; "
              "see the status column, then re-run with --resume", file=sys.stderr)
        return 1
    return 0


def _cmd_solve(args) -> int:
    from damper_casadi.nlp.pipeline import stage_table
    from damper_casadi.nlp.problems import build_problem, load_problem_spec

    if args.starts is not None:
        return _cmd_multistart(args)
    spec = load_problem_spec(args.problem)
    problem = build_problem(spec, lap_file=args.lap, quick=args.quick)
    out = Path(args.out) if args.out else None
    if out is not None:
        if out.exists() and not out.is_dir():
            raise DamperCasadiError(f"--out '{out}' exists and is not a directory")
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    say(f"{spec.name}: {spec.description}" if spec.description else spec.name)
    say(f"lap {problem.lap.name}: {problem.lap.duration:.1f} s at {problem.lap.dt * 1000:.3g} ms; "
        f"free {', '.join(f.name for f in problem.free)}")
    res = problem.solve(progress=lambda m: _say("  " + m))  # on stderr, also with --json
    if out is not None:
        from damper_casadi.inputs.lap import write_atomic

        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / f"{spec.name}.json", json.dumps(res.to_dict(), indent=2))
        from damper_casadi.plotting import _plt

        _plt().close(res.plot(out / f"{spec.name}.png", units=args.units))
        from damper_casadi.nlp.dyno import write_result_table

        write_result_table(res, out / f"{spec.name}_dampers.csv")
    if args.json:
        print(_json_text(res.to_dict(), indent=2))
    else:
        print(stage_table(res, args.units))
        if out is not None:
            print(f"wrote {out / (spec.name + '.json')}, {out / (spec.name + '.png')} and the dyno table "
                  f"{out / (spec.name + '_dampers.csv')}")
    if not res.success:
        print(f"damper-casadi: error: {spec.name}: Ipopt did not converge ({res.status}); the last iterate is "
              "shown above, not a result", file=sys.stderr)
        return 1
    return 0


def _cmd_run(args) -> int:
    from damper_casadi.nlp.pipeline import run_pipeline

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    out = run_pipeline(out_dir=args.out, quick=args.quick, lap_file=args.lap, progress=say, units=args.units)
    rows = out["stages"]
    if args.json:
        print(_json_text(out["report"], indent=2))  # what report.json holds: stages, quick, lap_file
    else:
        print(_run_table(rows, args.units))
        if args.out:
            print(f"wrote {args.out}/: report.json and, per stage, its result file <stage>.json (what 'solve "
                  "--out' writes), a plot and a dyno table")
    failed = [r for r in rows if not r["success"]]
    if failed:
        print("damper-casadi: error: " + "; ".join(f"stage {r['name']} did not converge ({r['status']})"
                                                   for r in failed), file=sys.stderr)
        return 1
    return 0


def _run_table(rows: list, units: str | None = None) -> str:
    """The summary of ``run``: one line per stage, columns as wide as their widest entry (Ipopt's
    longest status is 34 characters), parameters with their units in one system (``units``;
    default SI, US for the thesis's raw set), a parameter on a bound marked with ``*``."""
    from damper_casadi.nlp.result import default_units, display_value

    def objective(r):
        if r["name"] == "tire_objective":
            return f"{r['lateral_g']:.4f} g"
        return f"{r['objective_label']} {r['objective']:.6g} {r['objective_unit']}"

    def params(r):
        kinds = r.get("kinds")
        if kinds is None:
            return ", ".join(f"{k}={v:.4g}" for k, v in r["params"].items())
        u = units or default_units(r)
        marks = r.get("on_bounds") or {}
        return ", ".join("{}={:.4g} {}{}".format(k, *display_value(kinds.get(k, "unspecified"), v, u),
                                                 "*" if k in marks else "")
                         for k, v in r["params"].items())

    cells = [(r["name"], r["status"] + (" (polished)" if r.get("polished") else ""), objective(r),
              str(r["iterations"]), f"{r['wall_s']:.1f}", params(r)) for r in rows]
    head = ("stage", "status", "objective", "iter", "wall [s]", "parameters")
    w = [max(len(head[i]), *(len(c[i]) for c in cells)) for i in range(5)]

    def fmt(c):
        return f"{c[0]:<{w[0]}}  {c[1]:<{w[1]}}  {c[2]:>{w[2]}}  {c[3]:>{w[3]}}  {c[4]:>{w[4]}}  {c[5]}"

    lines = [fmt(head)] + [fmt(c) for c in cells]
    if any(r.get("on_bounds") for r in rows):
        lines.append("* on (or within 0.1 % of) a bound: the optimum there is the bound's; see each stage's table")
    return "\n".join(lines)


def _cmd_export_c(args) -> int:
    from damper_casadi.codegen import export_c

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    summary = export_c(args.model, args.out, params=args.params, problem=args.problem, lap_file=args.lap,
                       options=_parse_options(args.option), fitted=args.fitted, check=args.check, quick=args.quick,
                       progress=say, integrator=args.integrator)
    check = summary.get("check")
    if args.json:
        print(_json_text({"model": summary["model"], "out": summary["out"], "library": str(Path(summary["out"]) / summary["library"]),
                          "header": summary["header"], "functions": [f["name"] for f in summary["functions"]],
                          "cache_hit": summary["build"]["cache_hit"], "wall_s": summary["wall_s"],
                          "check": check}, indent=2))
    else:
        print(f"wrote {summary['out']}/: {summary['sources'][0]}, {summary['header']}, {summary['library']}, "
              "example_main.c (+ example), example_inputs.txt, Makefile, manifest.json")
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


def _model_from_args(args):
    from damper_casadi.catalog import Model

    return Model.load(args.model, params=args.params, **_parse_options(args.option))


def _cmd_root_locus(args) -> int:
    from damper_casadi.analysis.rootlocus import root_locus

    model = _model_from_args(args)
    rl = root_locus(model, gain=args.gain, to=args.to, start=args.start)
    if args.out:
        rl.plot(args.out)
    if args.json:
        print(_json_text(rl.to_dict(), indent=2))
    else:
        print(f"root locus of {model.name} ({model.parameters.name}): {rl.gain} moves {', '.join(rl.parameters)}, "
              f"{len(rl.gains)} steps")
        print(rl.format_table(0))
        print(rl.format_table(-1))
        if args.out:
            print(f"wrote {args.out}")
    return 0


def _cmd_rms(args) -> int:
    from damper_casadi.analysis.random_road import frequency_response, optimal_damping, rms_response, road_intensity

    model = _model_from_args(args)
    if args.road_intensity is not None:
        W, road_class = float(args.road_intensity), None
    else:
        road_class = args.road_class
        W = road_intensity(road_class, args.speed)
    res = rms_response(model, W, speed=args.speed, road_class=road_class, road_model=args.road_model)
    d = res.to_dict()
    optima = {}
    if args.optimal:
        dp = [n for n in model.dynamics.param_names if n == "c" or n == "c1"]
        if not dp:
            raise DamperCasadiError(f"--optimal needs a model with one damping parameter c (a quarter car); "
                                    f"'{model.name}' has {', '.join(model.dynamics.param_names)}")
        for out in res.rms:
            optima[out] = optimal_damping(model, out, W, parameter=dp[0], speed=args.speed, road_class=road_class,
                                          road_model=args.road_model)
        d["optimal_damping_N_s_m"] = optima
    if args.bode:
        frequency_response(model).plot(args.bode)
    if args.json:
        print(_json_text(d, indent=2))
    else:
        print(res.format_table())
        for out, o in optima.items():
            tail = " (at the bound: more damping always lowers it)" if o["at_bound"] else ""
            print(f"  minimum of {out}: c = {o['value']:.5g} N*s/m -> {o['rms']:.5g} {res.units[out]}{tail}")
        if args.bode:
            print(f"wrote {args.bode}")
    return 0


def _model_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="a bundled model's name (see 'damper-casadi models') or the path of a model "
                                      ".py file (executed when loaded)")
    parser.add_argument("--params", default="unm_fsae_2007", metavar="NAME_OR_PATH",
                        help="parameter set name or TOML path (default: unm_fsae_2007)")
    parser.add_argument("--option", action="append", metavar="KEY=VALUE",
                        help="model build option, repeatable (e.g. damper=knee, inerters=false, exact_angles=true)")


def _backend_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--dask", metavar="local|ADDRESS", help="run on a Dask cluster: a local one, or the scheduler "
                                                           "at ADDRESS (tcp://host:8786)")
    g.add_argument("--serial", action="store_true", help="run in this process (default: local processes)")
    parser.add_argument("--workers", type=int, metavar="N", help="worker processes (default: all cores)")


def _lap_output_arguments(parser: argparse.ArgumentParser, csv: bool = True) -> None:
    """--out (the lap as CSV), --plot and --json, shared by the lap subcommands."""
    if csv:
        parser.add_argument("--out", metavar="LAP.csv", help="write the lap as CSV")
    parser.add_argument("--plot", metavar="LAP.png", help="write a plot of the lap")
    parser.add_argument("--json", action="store_true", help="print JSON")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="damper-casadi",
        description="Symbolic suspension models, CasADi dynamics and optimal dampers (after Robinson 2009).",
    )
    p.add_argument("--version", action="version", version=f"damper-casadi {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    sp_models = sub.add_parser("models", help="list the bundled models, parameter sets and problems, or show one "
                                              "model (a bundled name or your model file)")
    sp_models.add_argument("model", nargs="?", help="a bundled model or a model .py file: show its parameters "
                                                   "(kind, unit, description), inputs, outputs and options")
    sp_models.add_argument("--json", action="store_true", help="print JSON")
    sp_models.set_defaults(func=_cmd_models)

    sp_modes = sub.add_parser(
        "modes", help="undamped natural frequencies and mode shapes of a model (thesis section 4.6)"
    )
    _model_arguments(sp_modes)
    sp_modes.add_argument("--json", action="store_true", help="print JSON")
    sp_modes.set_defaults(func=_cmd_modes)

    sp_run = sub.add_parser("run", help="the main job: the thesis's method end to end on the built-in default")
    sp_run.add_argument("--out", metavar="DIR", help="write report.json and plots here")
    sp_run.add_argument("--quick", action="store_true", help="a short lap (1 s at 5 ms): for CI and first impressions")
    sp_run.add_argument("--lap", metavar="LAP.csv", help="drive every fit with this lap instead of the built-in one")
    sp_run.add_argument("--json", action="store_true", help="print JSON")
    sp_run.add_argument("--units", choices=["si", "us"], help="units of the printed parameters (default: SI; "
                                                              "US customary for the thesis's raw parameter set)")
    sp_run.set_defaults(func=_cmd_run)

    sp_solve = sub.add_parser("solve", help="solve one fit problem (bundled name or a .toml path)")
    sp_solve.add_argument("problem", help="problem name (roll2_linear, full7_knee4, ...) or a problem .toml")
    sp_solve.add_argument("--lap", metavar="LAP.csv", help="drive the fit with this lap")
    sp_solve.add_argument("--quick", action="store_true", help="a short lap (1 s at 5 ms)")
    sp_solve.add_argument("--out", metavar="DIR", help="write <problem>.json and <problem>.png here")
    sp_solve.add_argument("--starts", type=int, metavar="N", help="multi-start: N Sobol starts inside the bounds "
                                                                  "(plus the problem's own); distinct optima")
    sp_solve.add_argument("--seed", type=int, default=0, help="seed of the Sobol starts (default 0)")
    _backend_arguments(sp_solve)
    sp_solve.add_argument("--json", action="store_true", help="print JSON")
    sp_solve.add_argument("--units", choices=["si", "us"], help="units of the printed table (default: SI; US "
                                                                "customary for the thesis's raw parameter set)")
    sp_solve.set_defaults(func=_cmd_solve)

    sp_sweep = sub.add_parser("sweep", help="a design sweep: the optimal damper over a grid or sample of cars, "
                                            "laps and roads")
    sp_sweep.add_argument("sweep", help="sweep file (.toml); see damper_casadi/nlp/sweep.py")
    sp_sweep.add_argument("--out", metavar="DIR", help="output folder (default sweep_<name>)")
    sp_sweep.add_argument("--resume", action="store_true", help="solve only the points missing or failed in DIR")
    _backend_arguments(sp_sweep)
    sp_sweep.add_argument("--json", action="store_true", help="print JSON")
    sp_sweep.set_defaults(func=_cmd_sweep)

    sp_pa = sub.add_parser("pareto", help="the trade-off front between two objective terms (epsilon constraints)")
    sp_pa.add_argument("problem", help="problem name or .toml (its model, free parameters, lap and road)")
    sp_pa.add_argument("--objectives", required=True, metavar="A,B",
                       help="two terms: load_transfer, axle_load_transfer, grip, road_holding, comfort, travel "
                            "(A is optimised, B held at each epsilon)")
    sp_pa.add_argument("--points", type=int, default=7, help="points on the front, the two ends included (default 7)")
    sp_pa.add_argument("--quick", action="store_true", help="the short lap (1 s at 5 ms)")
    sp_pa.add_argument("--lap", metavar="LAP.csv", help="drive the fits with this lap")
    sp_pa.add_argument("--out", metavar="DIR", help="output folder (default pareto_<problem>)")
    sp_pa.add_argument("--resume", action="store_true", help="solve only the points missing, failed or stale in DIR")
    _backend_arguments(sp_pa)
    sp_pa.add_argument("--json", action="store_true", help="print JSON")
    sp_pa.set_defaults(func=_cmd_pareto)

    sp_dt = sub.add_parser("damper-table", help="a fit's damper curves as a dyno table: force at piston velocities, "
                                               "bump and rebound, a force-velocity plot and a dyno loop")
    sp_dt.add_argument("result", help="a fit's result file (<problem>.json from solve --out or run --out)")
    from damper_casadi.nlp.dyno import DEFAULT_VELOCITIES

    sp_dt.add_argument("--velocities", default=DEFAULT_VELOCITIES, metavar="LIST UNIT",
                       help=f"piston speeds, one unit for the list (default: '{DEFAULT_VELOCITIES}')")
    sp_dt.add_argument("--units", default="both", choices=["si", "us", "both"], help="table units (default both)")
    sp_dt.add_argument("--motion-ratio", type=float, default=1.0, metavar="MR",
                       help="damper travel per wheel travel: convert the wheel-rate model's curve to the damper's "
                            "(default 1: the table is at the wheel)")
    sp_dt.add_argument("--stroke", type=float, default=0.025, metavar="M", help="dyno test stroke [m] (default 0.025)")
    sp_dt.add_argument("--frequency", type=float, default=2.0, metavar="HZ", help="dyno test frequency (default 2)")
    sp_dt.add_argument("--out", metavar="TABLE.csv", help="write the table as CSV")
    sp_dt.add_argument("--plot", metavar="CURVE.png", help="write the force-velocity plot and the dyno loop")
    sp_dt.add_argument("--json", action="store_true", help="print JSON")
    sp_dt.set_defaults(func=_cmd_damper_table)

    sp_rl = sub.add_parser("root-locus", help="poles against a damping gain swept from zero (thesis section 4.6)")
    _model_arguments(sp_rl)
    sp_rl.add_argument("--gain", default="all", metavar="NAME",
                       help="all (mean damping, dampers in proportion; the thesis's gain), front, rear, or any "
                            "parameter name (default: all)")
    sp_rl.add_argument("--to", type=float, metavar="VALUE", help="end of the sweep, SI (default: the current value)")
    sp_rl.add_argument("--start", type=float, default=0.0, metavar="VALUE", help="start of the sweep (default 0)")
    sp_rl.add_argument("--out", metavar="FIG.png", help="write the s-plane plot")
    sp_rl.add_argument("--json", action="store_true", help="print JSON (initial and final poles)")
    sp_rl.set_defaults(func=_cmd_root_locus)

    sp_rms = sub.add_parser("rms", help="RMS travel, dynamic tyre load and body acceleration on a random road")
    _model_arguments(sp_rms)
    g = sp_rms.add_mutually_exclusive_group()
    g.add_argument("--road-class", default="B", metavar="A-H", help="ISO 8608 class (default B)")
    g.add_argument("--road-intensity", type=float, metavar="W",
                   help="two-sided white-noise intensity of road velocity [m^2/s] instead of a class")
    sp_rms.add_argument("--speed", type=float, default=20.0, metavar="V", help="speed [m/s] (default 20)")
    sp_rms.add_argument("--road-model", choices=["independent", "tracks"],
                        help="one white track per road input, or left/right coherent tracks with the rear delayed "
                             "(default: tracks on a four-wheel car)")
    sp_rms.add_argument("--optimal", action="store_true",
                        help="also the damping that minimises each RMS (a model with one damping parameter c)")
    sp_rms.add_argument("--bode", metavar="FIG.png", help="write the frequency response of tyre loads and body "
                                                          "accelerations to each road input")
    sp_rms.add_argument("--json", action="store_true", help="print JSON (RMS per output, SI)")
    sp_rms.set_defaults(func=_cmd_rms)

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
    sp_ex.add_argument("--lap", metavar="LAP.csv", help="the lap the whole-lap simulation is sized for "
                                                        "(default: the built-in lap, or the problem's)")
    sp_ex.add_argument("--quick", action="store_true", help="size the functions for the short lap (1 s at 5 ms)")
    sp_ex.add_argument("--out", required=True, metavar="DIR", help="write the export here")
    sp_ex.add_argument("--check", action="store_true", help="compile, load through casadi.external and ctypes, "
                                                            "compare every function with CasADi and the simulation "
                                                            "with CVODES; exit 1 on mismatch")
    sp_ex.add_argument("--json", action="store_true", help="print JSON")
    sp_ex.set_defaults(func=_cmd_export_c)

    sp_tire = sub.add_parser("tire-optimum", help="objective identification: max lateral g of the Pacejka tyres")
    sp_tire.add_argument("--plot", metavar="FIG.png", help="plot lateral g against load transfer")
    sp_tire.add_argument("--json", action="store_true", help="print JSON")
    sp_tire.set_defaults(func=_cmd_tire_optimum)

    sp_lap = sub.add_parser("lap", help="make, import and inspect laps (the inputs that drive the models)")
    lap_sub = sp_lap.add_subparsers(dest="lap_command", metavar="LAP_COMMAND")
    lap_sub.required = True

    ft = lap_sub.add_parser("from-track", help="quasi-steady-state lap simulation on a track map")
    ft.add_argument("track", help="bundled map (FSG, skidpad) or a file: cone-map .yaml, TUMFTM or x,y .csv")
    ft.add_argument("--laps", type=int, default=None, help="laps back to back (default: about 80 s of laps)")
    ft.add_argument("--dt", type=float, default=0.005, help="time step of the lap [s] (default 0.005)")
    ft.add_argument("--mass", type=float, default=295.0, help="car and driver [kg] (default 295)")
    ft.add_argument("--ay-max", type=float, default=1.5, help="lateral grip [g] (default 1.5)")
    ft.add_argument("--ax-traction", type=float, default=1.0, help="traction limit [g] (default 1.0)")
    ft.add_argument("--ax-brake", type=float, default=1.5, help="braking limit [g] (default 1.5)")
    ft.add_argument("--power", type=float, default=50.0, help="power at the wheels [kW] (default 50)")
    ft.add_argument("--cda", type=float, default=1.0, help="drag area [m^2] (default 1.0)")
    ft.add_argument("--v-max", type=float, default=108.0, help="top speed [km/h] (default 108)")
    _lap_output_arguments(ft)
    ft.set_defaults(func=_cmd_lap_from_track)

    im = lap_sub.add_parser("import", help="a logged run (CSV) -> lap")
    im.add_argument("log", help="CSV export of a logger")
    im.add_argument("--preset", choices=["openlap"], help="a known export format")
    im.add_argument("--map", metavar="SPEC",
                    help="column map CHANNEL=COLUMN[:UNIT],... with channels time, distance, ay, ax, az, speed, "
                         "yaw_rate; units like s, g, m/s^2, km/h, mph, km, deg/s")
    im.add_argument("--rate", type=float, help="sample rate [Hz] when the log has no time base")
    im.add_argument("--dt", type=float, help="resample to this step [s]")
    im.add_argument("--lowpass", type=float, metavar="HZ", help="zero-phase low-pass filter cutoff [Hz]")
    im.add_argument("--scale-g", type=float, metavar="G", help="scale a_y and a_x to this peak lateral grip [g]")
    _lap_output_arguments(im)
    im.set_defaults(func=_cmd_lap_import)

    sh = lap_sub.add_parser("show", help="summary (and plot) of a lap CSV")
    sh.add_argument("lap", help="a lap CSV written by 'lap from-track' or 'lap import'")
    _lap_output_arguments(sh, csv=False)
    sh.set_defaults(func=_cmd_lap_show)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import os

    empty = [f"--{k.replace('_', '-')}" for k in ("out", "plot", "lap", "params", "problem", "model", "fitted")
             if getattr(args, k, None) == ""]
    if empty:
        print(f"damper-casadi: error: {', '.join(empty)} is empty: give a path", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a full device shows here, while the error can still be reported
        return code
    except DamperCasadiError as e:
        msg = str(e).replace("\n", " ")
        print(f"damper-casadi: error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("damper-casadi: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. head, which stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # a read-only folder, a full disk, a full stdout
        where = f" '{e.filename}'" if getattr(e, "filename", None) else " (standard output)" \
            if e.errno in (28, 5) else ""
        print(f"damper-casadi: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to a full stdout
        except OSError:
            pass
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
