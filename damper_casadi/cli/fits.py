"""Commands that fit: ``run`` (the thesis's method end to end), ``solve`` (one problem, or a multi-start),
``sweep`` (design sweeps) and ``pareto`` (trade-off fronts)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from damper_casadi.cli.common import (
    _backend,
    _backend_arguments,
    _json_text,
    _say,
)
from damper_casadi.errors import DamperCasadiError


def _cmd_run(args) -> int:
    from damper_casadi.pipeline import run_pipeline

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    from damper_casadi.fit.problem_file import parse_sets

    if args.report and not args.out:
        raise DamperCasadiError("--report writes report.html into the run's folder: give --out DIR")
    out = run_pipeline(out_dir=args.out, quick=args.quick, lap_file=args.lap, progress=say, units=args.units,
                       params=args.params, sets=parse_sets(args.set), dt=args.dt, resume=args.resume,
                       confidence=not args.no_confidence)
    rows = out["stages"]
    if args.json:
        print(_json_text(out["report"], indent=2))  # what report.json holds: stages, quick, lap_file
    else:
        from damper_casadi.cli.report import run_table

        print(run_table(rows, args.units))
        if args.out:
            print(f"wrote {args.out}/: report.json and, per stage, its result file <stage>.json (what 'solve "
                  "--out' writes), a plot, a dyno table, the lap at the optimum (<stage>_trajectory.csv, units in "
                  "its header; also .parquet where pyarrow is installed) and <stage>.mat (the fit for MATLAB)")
    if args.report:
        from damper_casadi.cli.report import write_report

        say(f"wrote {write_report(args.out, args.units)} (the run on one page, self-contained)")
    for r in rows:
        if r.get("step_warning"):
            print(f"damper-casadi: warning: {r['name']}: {r['step_warning']}", file=sys.stderr)
    failed = [r for r in rows if not r["success"]]
    if failed:
        print("damper-casadi: error: " + "; ".join(f"stage {r['name']} did not converge ({r['status']})"
                                                   for r in failed), file=sys.stderr)
        return 1
    return 0


def _with_sets(spec, args):
    """``spec`` with the command line's ``--set NAME=VALUE`` values among its fixed parameters,
    and its ``--dt``."""
    from damper_casadi.fit.problem_file import parameter_overrides, parse_sets, with_overrides, with_step

    spec = with_overrides(spec, parameter_overrides(spec, parse_sets(getattr(args, "set", None))))
    return with_step(spec, getattr(args, "dt", None))


SET_HELP = ('a fixed parameter of the car, with its unit, replacing the parameter set\'s (repeatable), e.g. '
            '--set Iyy="140 kg*m^2"')
DT_HELP = ('the integration step: "auto" (the bundled problems\' default: 5 ms, halved until the step check '
           'passes, to 0.625 ms) or a fixed time with its unit, e.g. 2.5ms (refused where it fails its check)')


def _cmd_solve(args) -> int:
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec
    from damper_casadi.pipeline import stage_table

    if args.starts is not None:
        return _cmd_multistart(args)
    if getattr(args, "screen", False):
        raise DamperCasadiError("--screen screens the starts of a multi-start: give --starts N too")
    if getattr(args, "resume", False):
        raise DamperCasadiError("--resume goes on from an interrupted multi-start: give --starts N (and its --out)")
    if args.lap:
        from damper_casadi.inputs import Lap
        from damper_casadi.plausibility import warn_implausible_lap

        warn_implausible_lap(Lap.from_csv(args.lap))
    if str(args.problem).lower().endswith(".json"):
        spec, problem = _problem_of_result(args)
    else:
        spec = _with_sets(load_problem_spec(args.problem), args)
        problem = build_problem(spec, lap_file=args.lap, quick=args.quick, warm=_warm_from(args, spec))
    if hasattr(problem, "scenarios"):
        return _solve_scenarios(args, spec, problem)
    if getattr(spec, "clicks", ()):
        return _solve_clicks(args, spec, problem)
    problem = problem.checked()
    out = Path(args.out) if args.out else None
    if out is not None:
        if out.exists() and not out.is_dir():
            raise DamperCasadiError(f"--out '{out}' exists and is not a directory")
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    say(f"{spec.name}: {spec.description}" if spec.description else spec.name)
    say(f"lap {problem.lap.name}: {problem.lap.duration:.1f} s at {problem.lap.dt * 1000:.3g} ms; "
        f"free {', '.join(f.name for f in problem.free)}")
    res = problem.solve(progress=lambda m: _say("  " + m))  # on stderr, also with --json
    if not args.no_confidence:
        from damper_casadi.fit.confidence import attach_confidence

        attach_confidence(problem, res, progress=say)
    if out is not None:
        files = res.write_files(out, spec.name, problem.model, args.units)
    if args.json:
        print(_json_text(res.to_dict(), indent=2))
    else:
        print(stage_table(res, args.units))
        if out is not None:
            print("wrote " + ", ".join(str(f) for f in files["written"])
                  + (f"; no dyno table ({files['no_table']})" if files["no_table"] else ""))
    if res.step_check.get("warning"):
        print(f"damper-casadi: warning: {spec.name}: {res.step_check['warning']}", file=sys.stderr)
    if not res.success:
        print(f"damper-casadi: error: {spec.name}: {res.failure_reason}; the last iterate is shown above, not a "
              "result", file=sys.stderr)
        return 1
    return 0


def _solve_clicks(args, spec, problem) -> int:
    """``solve`` of a problem whose free parameters are clicks: the clicks search over its maps."""
    from damper_casadi.studies.clicks import click_search

    _say(f"{spec.name}: the clicks of {', '.join(f'{a} ({Path(m).name})' for a, m, _ in spec.clicks)}")
    res = click_search(problem, progress=_say)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        from damper_casadi.inputs.lap import write_atomic

        write_atomic(out / f"{spec.name}.json", _json_text(res.to_dict(), indent=2))
    if args.json:
        print(_json_text(res.to_dict(), indent=2))
    else:
        print(f"{res.problem}: {res.combinations} combinations, {res.method} ({len(res.ranked)} evaluated, "
              f"{res.seconds:.1f} s)")
        print(res.format_table())
    return 0


def _solve_scenarios(args, spec, problem) -> int:
    """``solve`` of a multi-scenario problem: the joint optimum and the regret table."""
    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        raise DamperCasadiError(f"--out '{out}' exists and is not a directory")
    _say(f"{spec.name}: {spec.description}" if spec.description else spec.name)
    for name, weight, p in problem.scenarios:
        _say(f"  scenario {name} (weight {weight:g}): lap {p.lap.name}, {p.lap.duration:.1f} s; "
             f"{p.bound_objective().terms[0].label if len(p.bound_objective().terms) == 1 else 'weighted terms'}")
    _say(f"  free {', '.join(f.name for f in problem.free)}; {problem.aggregate} aggregate")
    res = problem.solve(progress=_say)
    if out is not None:
        from damper_casadi.inputs.lap import write_atomic

        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / f"{spec.name}.json", _json_text(res.to_dict(), indent=2))
    if args.json:
        print(_json_text(res.to_dict(), indent=2))
    else:
        print(res.format_table())
        if out is not None:
            print(f"wrote {out / (spec.name + '.json')}")
    if not res.success:
        print(f"damper-casadi: error: {spec.name}: the joint fit ended {res.status}; the last iterate is shown "
              f"above, not a result", file=sys.stderr)
        return 1
    return 0


def _problem_of_result(args):
    """``solve R.json``: the fit a result file embeds, solved again as it was (its spec, its
    start; ``--lap`` may replace its lap)."""
    from damper_casadi.fit.rebuild import problem_from_result
    from damper_casadi.textfile import read_json

    given = [f for f, v in (("--set", args.set), ("--dt", args.dt), ("--quick", args.quick),
                            ("--from", getattr(args, "from_result", None))) if v]
    if given:
        raise DamperCasadiError(f"solve {args.problem}: {', '.join(given)} cannot change a result's fit, which is "
                                "solved again as it was; to change it, solve its problem file with --from "
                                f"{args.problem} (a warm start from this result)")
    d = read_json(Path(args.problem), "result file", DamperCasadiError)
    problem = problem_from_result(d, args.problem, at_fit_step=False, lap_file=args.lap)
    return problem.spec, problem


def _warm_from(args, spec) -> dict | None:
    """``--from R.json``: the free parameters of ``spec`` that the result fitted, started at its
    optimum (said on standard error); None without ``--from``."""
    src = getattr(args, "from_result", None)
    if not src:
        return None
    from damper_casadi.textfile import read_json

    d = read_json(Path(src), "result file", DamperCasadiError)
    params = d.get("params") if isinstance(d, dict) else None
    if not isinstance(params, dict):
        raise DamperCasadiError(f"--from '{src}': not a result file (it has no 'params' table of fitted values)")
    warm = {k: float(v) for k, v in params.items() if k in spec.free and isinstance(v, (int, float))}
    if not warm:
        raise DamperCasadiError(f"--from '{src}': none of its fitted parameters ({', '.join(params) or 'none'}) is "
                                f"free in problem '{spec.name}' (free: {', '.join(spec.free)})")
    _say(f"starting {', '.join(warm)} at the optimum of {src}"
         + (f"; {', '.join(k for k in spec.free if k not in warm)} at the problem's own start"
            if len(warm) < len(spec.free) else ""))
    return warm


def _cmd_multistart(args) -> int:
    from damper_casadi.studies.batch import ProblemRecipe
    from damper_casadi.studies.multistart import multistart

    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    from damper_casadi.fit.problem_file import load_problem_spec

    if args.starts < 1:  # before anything is announced or built
        raise DamperCasadiError(f"--starts must be at least 1, got {args.starts}")

    from damper_casadi.fit.scenarios import refuse_study

    refuse_study(load_problem_spec(args.problem), "a multi-start")
    sets = tuple(_with_sets(load_problem_spec(args.problem), args).overrides.items())
    recipe = ProblemRecipe(str(args.problem), lap_file=args.lap, quick=args.quick, overrides=sets, dt=args.dt)
    backend, address = _backend(args)
    say(f"{args.problem}: {args.starts} Sobol starts (seed {args.seed}) and the problem's own start, on {backend}"
        + (f" ({address})" if address else ""))
    from damper_casadi.interrupt import Interrupted

    journal = None
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        journal = Path(args.out) / f"{load_problem_spec(args.problem).name}_starts.jsonl"
    elif getattr(args, "resume", False):
        raise DamperCasadiError("--resume reads the starts an earlier run kept in --out DIR: give --out")
    try:
        res = multistart(recipe, args.starts, seed=args.seed, backend=backend, workers=args.workers,
                         dask_address=address, progress=say, screen=bool(getattr(args, "screen", False)),
                         journal=journal, resume=bool(getattr(args, "resume", False)))
    except KeyboardInterrupt as e:  # Interrupted, or Ctrl-C between two solves
        if journal is not None:
            from damper_casadi.studies import journal as jr

            kept = len(jr.read_rows(journal))
            if not kept:
                raise Interrupted(f"{str(e) or 'interrupted'}; no whole-lap solve had finished, so nothing is kept "
                                  f"(--resume starts again)") from None
            raise Interrupted(f"{str(e) or 'interrupted'}; {kept} whole-lap solve(s) are kept in {journal}: run the same "
                              f"command with --resume to solve the rest") from None
        raise Interrupted(f"{str(e) or 'interrupted'}; the starts solved so far are listed above, not kept: give --out DIR to keep "
                          f"them (and --resume to go on)") from None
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


def _journalled_study(run, spec, out, **kw) -> dict:
    """``run(spec, out, **kw)`` (a sweep or a front, journalled in ``out``); Ctrl-C says what it kept."""
    from damper_casadi.interrupt import Interrupted

    try:
        return run(spec, out, **kw)
    except KeyboardInterrupt as e:  # Interrupted, or Ctrl-C between two solves
        raise Interrupted(f"{str(e) or 'interrupted'}; the points solved are kept in {out}/: re-run with --resume to "
                          f"solve the rest") from None


def _cmd_sweep(args) -> int:
    import dataclasses

    from damper_casadi.fit.problem_file import load_problem_spec
    from damper_casadi.fit.scenarios import refuse_study
    from damper_casadi.studies.design_sweep import load_sweep, run_sweep
    from damper_casadi.studies.results import SweepResult

    spec = load_sweep(args.sweep)
    refuse_study(load_problem_spec(spec.problem), "a design sweep")
    sets = _with_sets(load_problem_spec(spec.problem), args).overrides
    clash = sorted(set(sets) & set(spec.dimensions))
    if clash:
        raise DamperCasadiError(f"--set {', '.join(clash)}: the sweep '{spec.path}' varies it; remove it from --set "
                                "or from the sweep")
    spec = dataclasses.replace(spec, overrides=tuple(sorted(sets.items())))
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    backend, address = _backend(args)
    out = args.out or f"sweep_{spec.name}"
    summary = _journalled_study(run_sweep, spec, out, backend=backend, workers=args.workers, dask_address=address,
                                resume=args.resume, progress=say)
    if args.json:
        print(_json_text(summary, indent=2, default=str))
    else:
        print(SweepResult.from_dict(summary).format_table(len(spec.dimensions)))
    if summary["failed"]:
        print(f"damper-casadi: error: {summary['failed']} of {summary['points']} points failed or are missing; "
              "see the status column, then re-run with --resume", file=sys.stderr)
        return 1
    return 0


def _cmd_pareto(args) -> int:
    from damper_casadi.studies.pareto import ParetoSpec, run_pareto

    objectives = tuple(x.strip() for x in args.objectives.split(",") if x.strip())
    from damper_casadi.fit.problem_file import load_problem_spec
    from damper_casadi.fit.scenarios import refuse_study

    refuse_study(load_problem_spec(args.problem), "a Pareto front")
    sets = _with_sets(load_problem_spec(args.problem), args).overrides
    spec = ParetoSpec(str(args.problem), objectives, points=args.points, quick=args.quick, lap_file=args.lap,
                      overrides=tuple(sorted(sets.items())))
    say = _say  # progress on stderr, also with --json (its JSON is on stdout)
    backend, address = _backend(args)
    out = args.out or f"pareto_{Path(str(args.problem)).stem}"
    summary = _journalled_study(run_pareto, spec, out, backend=backend, workers=args.workers, dask_address=address,
                                resume=args.resume, progress=say)
    if args.json:
        print(_json_text(summary, indent=2, default=float))
    else:
        from damper_casadi.studies.results import ParetoResult

        print(ParetoResult.from_dict(summary).format_table())
    bad = summary["points"] - summary["converged"]
    if bad:
        print(f"damper-casadi: error: {bad} of {summary['points']} points failed; see the status column, then "
              "re-run with --resume", file=sys.stderr)
        return 1
    return 0


def add_commands(sub) -> None:
    """Add this family's subcommands to the ``damper-casadi`` parser."""
    sp_run = sub.add_parser("run", help="the main job: the thesis's method end to end on the built-in default")
    sp_run.add_argument("--out", metavar="DIR", help="write report.json and plots here")
    sp_run.add_argument("--quick", action="store_true", help="a short lap (the first 1 s at the problem's step): for CI and first impressions")
    sp_run.add_argument("--lap", metavar="LAP.csv", help="drive every fit with this lap instead of the built-in one")
    sp_run.add_argument("--report", action="store_true",
                        help="also write report.html in --out: every stage's table, figures, dyno table and "
                             "provenance on one self-contained page")
    sp_run.add_argument("--no-confidence", action="store_true",
                        help="skip each stage's bands within 0.1 %% and 1 %% of its optimum (on the full lap about "
                             "15 s a four-parameter stage)")
    sp_run.add_argument("--json", action="store_true", help="print JSON")
    sp_run.add_argument("--units", choices=["si", "us"], help="units of the printed parameters (default: SI; "
                                                              "US customary for the thesis's raw parameter set)")
    sp_run.add_argument("--params", metavar="SET", help="parameter set for every stage: a bundled set's name or a "
                                                        "TOML file (default: each stage's own, unm_fsae_2007)")
    sp_run.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP + "; applies to every stage "
                                                                                        "whose model has NAME")
    sp_run.add_argument("--dt", metavar="auto|TIME", help=DT_HELP)
    sp_run.add_argument("--resume", action="store_true", help="go on from a run that Ctrl-C interrupted: the "
                                                              "stages it finished in --out DIR are kept, the rest "
                                                              "solved (the same options as that run)")
    sp_run.set_defaults(func=_cmd_run)

    sp_solve = sub.add_parser("solve", help="solve one fit problem (bundled name or a .toml path)")
    sp_solve.add_argument("problem", help="problem name (roll2_linear, full7_knee4, ...), a problem .toml, or a "
                                          "result .json (the same fit again, from the spec the result holds)")
    sp_solve.add_argument("--from", dest="from_result", metavar="RESULT.json",
                          help="start the free parameters at this result's optimum (a warm start)")
    sp_solve.add_argument("--lap", metavar="LAP.csv", help="drive the fit with this lap")
    sp_solve.add_argument("--quick", action="store_true", help="a short lap (the first 1 s at the problem's step)")
    sp_solve.add_argument("--no-confidence", action="store_true",
                          help="skip each free parameter's band within 0.1 %% and 1 %% of the optimum (a few "
                               "dozen laps simulated at the band's ends)")
    sp_solve.add_argument("--out", metavar="DIR", help="write <problem>.json and <problem>.png here")
    sp_solve.add_argument("--starts", type=int, metavar="N", help="multi-start: N Sobol starts inside the bounds "
                                                                  "(plus the problem's own); distinct optima")
    sp_solve.add_argument("--seed", type=int, default=0, help="seed of the Sobol starts (default 0)")
    sp_solve.add_argument("--screen", action="store_true",
                          help="multi-start: solve every start on the lap's first eighth first, then only one start "
                               "per optimum found there on the whole lap (laps of 8 s or more; see the README's "
                               "multi-start section)")
    sp_solve.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    sp_solve.add_argument("--dt", metavar="auto|TIME", help=DT_HELP)
    sp_solve.add_argument("--resume", action="store_true",
                          help="multi-start with --out: keep the starts an interrupted run journalled in DIR "
                               "(<problem>_starts.jsonl), solve the rest")
    _backend_arguments(sp_solve)
    sp_solve.add_argument("--json", action="store_true", help="print JSON")
    sp_solve.add_argument("--units", choices=["si", "us"], help="units of the printed table (default: SI; US "
                                                                "customary for the thesis's raw parameter set)")
    sp_solve.set_defaults(func=_cmd_solve)

    sp_sweep = sub.add_parser("sweep", help="a design sweep: the optimal damper over a grid or sample of cars, "
                                            "laps and roads")
    sp_sweep.add_argument("sweep", help="sweep file (.toml); see damper_casadi/studies/design_sweep.py")
    sp_sweep.add_argument("--out", metavar="DIR", help="output folder (default sweep_<name>)")
    sp_sweep.add_argument("--resume", action="store_true", help="solve only the points missing or failed in DIR")
    sp_sweep.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    _backend_arguments(sp_sweep)
    sp_sweep.add_argument("--json", action="store_true", help="print JSON")
    sp_sweep.set_defaults(func=_cmd_sweep)

    sp_pa = sub.add_parser("pareto", help="the trade-off front between two objective terms (epsilon constraints)")
    sp_pa.add_argument("problem", help="problem name or .toml (its model, free parameters, lap and road)")
    sp_pa.add_argument("--objectives", required=True, metavar="A,B",
                       help="two terms: load_transfer, axle_load_transfer, grip, road_holding, comfort, travel "
                            "(A is optimised, B held at each epsilon)")
    sp_pa.add_argument("--points", type=int, default=7, help="points on the front, the two ends included (default 7)")
    sp_pa.add_argument("--quick", action="store_true", help="the short lap (the first 1 s at the problem's step)")
    sp_pa.add_argument("--lap", metavar="LAP.csv", help="drive the fits with this lap")
    sp_pa.add_argument("--out", metavar="DIR", help="output folder (default pareto_<problem>)")
    sp_pa.add_argument("--resume", action="store_true", help="solve only the points missing, failed or stale in DIR")
    sp_pa.add_argument("--set", action="append", metavar="NAME=VALUE", help=SET_HELP)
    _backend_arguments(sp_pa)
    sp_pa.add_argument("--json", action="store_true", help="print JSON")
    sp_pa.set_defaults(func=_cmd_pareto)
