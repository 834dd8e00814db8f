"""The main job: the thesis's method end to end (``damper-casadi run``).

Stages, in the thesis's order, each warm-started from the previous:

1. ``tire_objective``: Eq. 4.10 maximised (equal tyre loads give the most grip);
2. ``roll2_linear``: 2DOF roll model, linear damper, slalom (5.1.1);
3. ``half4_linear``: 4DOF half car, linear damper, lap and road (5.1.2);
4. ``full7_linear``: 7DOF car, linear dampers front and rear (5.1.3);
5. ``full7_knee6``: knee dampers, six parameters, from the linear optimum (c1 = c2 = c) (5.2.1);
6. ``full7_knee4``: knee dampers, vt fixed, from the six-parameter optimum (5.2.2);
7. ``full7_inerter``: inerters on the four-parameter knee optimum (5.3);
8. ``full7_grip_knee4``: the four-parameter knee fit re-solved for lateral grip capacity
   (:class:`~damper_casadi.fit.objectives.Grip`), from the load-transfer optimum: the
   objective that the tyre study of stage 1 argues for, where total load transfer is
   nearly blind to the dampers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from damper_casadi.errors import DamperCasadiError

STAGES = ("tire_objective", "roll2_linear", "half4_linear", "full7_linear", "full7_knee6", "full7_knee4",
          "full7_inerter", "full7_grip_knee4")


def _warm_start(stage: str, results: dict) -> tuple[dict, dict]:
    """(start values, extra fixed values) for a stage from the results so far."""
    warm: dict = {}
    fixed: dict = {}
    lin = results.get("full7_linear")
    if stage == "full7_knee6" and lin is not None and lin.success:
        warm = {"c1f": lin.params["cf"], "c2f": lin.params["cf"], "c1r": lin.params["cr"], "c2r": lin.params["cr"]}
    if stage == "full7_knee4":
        k6 = results.get("full7_knee6")
        if k6 is not None and k6.success:
            warm = {k: k6.params[k] for k in ("c1f", "c2f", "c1r", "c2r")}
        elif lin is not None and lin.success:
            warm = {"c1f": lin.params["cf"], "c2f": lin.params["cf"], "c1r": lin.params["cr"], "c2r": lin.params["cr"]}
    if stage == "full7_grip_knee4":
        k4 = results.get("full7_knee4")
        if k4 is not None and k4.success:
            warm = dict(k4.params)
    if stage == "full7_inerter":
        k4 = results.get("full7_knee4")
        if k4 is not None and k4.success:
            fixed = dict(k4.params)
            from damper_casadi.catalog import parameter_specs

            specs = parameter_specs(k4.model)
            fixed.update({k: v for k, v in k4.fixed.items() if k in specs and specs[k].kind == "velocity"})
    return warm, fixed


def stage_table(result, units: str | None = None) -> str:
    """A results table like the thesis's Tables 5.1-5.5: initial, optimal, the objective, in
    one unit system (``units``: "si" or "us"; default SI, US for the thesis's raw set), a
    parameter on or within 0.1 % of a bound marked."""
    from damper_casadi.fit.display import default_units, display_value

    units = units or default_units(result)
    names = list(result.params)
    lines = [f"{'parameter':<10} {'initial':>12} {'optimal':>12}  unit"]
    marks = getattr(result, "on_bounds", {}) or {}
    for n in names:
        kind = result.kinds.get(n, "unspecified")
        a, unit = display_value(kind, result.initial_params[n], units)
        b, _ = display_value(kind, result.params[n], units)
        push = (getattr(result, "bound_pressure", {}) or {}).get(n)
        mark = f"  (at its {marks[n]} bound{', the optimum presses past it' if push else ''})" if n in marks else ""
        lines.append(f"{n:<10} {a:>12.4g} {b:>12.4g}  {unit}{mark}")
    label = result.objective_output
    lines.append(f"{label:<10} {result.initial_objective:>12.6g} {result.objective:>12.6g}  "
                 f"{result.objective_unit}" + ("  (maximised)" if result.objective_sense < 0 else ""))
    shown = {label}
    for k, v in result.terms.items():  # the terms of a weighted objective, and constrained ones
        if k not in shown:
            lines.append(f"{k:<10} {result.initial_terms.get(k, float('nan')):>12.6g} {v:>12.6g}  "
                         f"{result.term_units.get(k, '')}")
    lines.append(f"status {result.status}, {result.iterations} iterations, {result.wall_s:.1f} s")
    c = getattr(result, "step_check", None) or {}
    if "sweep_stages" in c:
        sw = c["sweep_stages"]
        lines.append(f"step check (every step's Newton iterations to a stage residual of {c['stage_tol']:g}, "
                     f"derivatives by the implicit function theorem): {'pass' if c['pass'] else 'FAIL'}, largest "
                     f"residual {sw.get('max_residual', float('nan')):.2g}, {sw.get('unconverged_steps')} step(s) "
                     f"above it, {sw.get('newton_iterations')} full iterations over the lap")
    elif "objective_rel_diff" in c:
        lines.append(f"step check ({c['newton_iterations']} Newton iterations, {c['newton_jacobian']} Jacobian): "
                     f"{'pass' if c['pass'] else 'FAIL'}, the objective within {c['objective_rel_diff']:.2g} of the "
                     f"converged step's (allowed {c['rtol']:g}; stage residual {c['stage_residual']:.2g})")
    if "halving_rel_diff" in c:
        verdict = "FAIL" if not c["halving_pass"] else "WARNING" if c.get("warning") else "pass"
        lines.append(f"h/2 check: {verdict}, the objective terms within {c['halving_rel_diff']:.2g} of the "
                     f"optimum simulated at half the step (warned past {c['halving_rtol']:g}, failed past "
                     f"{c['halving_fail_rtol']:g})" + (f": {c['warning']}" if c.get("warning") else ""))
    ride = getattr(result, "ride", None) or {}
    if ride:
        lines.append(f"ride at the optimum ({ride['output']}, ISO 2631-1 {ride['weighting'].capitalize()}): "
                     f"a_w {ride['a_w']:.4g} m/s^2 (unweighted {ride['rms']:.4g}), VDV {ride['vdv']:.4g} m/s^1.75 "
                     f"over {ride['duration_s']:.1f} s")
    lines.extend(confidence_lines(result, units))
    lines.extend(mode_lines(getattr(result, "modes", None) or {}))
    lines.extend(stop_lines(getattr(result, "stops", None) or {}))
    return "\n".join(lines)


def confidence_lines(result, units: str | None = None) -> list[str]:
    """Each free parameter's band within 0.1 % (and 1 %) of the optimum in the table's ``units``
    (a heading and a line each), or why there is none."""
    conf = getattr(result, "confidence", None) or {}
    if not conf:
        return []
    if conf.get("error"):
        return [f"confidence: none ({conf['error']})"]
    from damper_casadi.fit.confidence import band_lines
    from damper_casadi.fit.display import default_units, display_value

    units = units or default_units(result)

    def show(name, value):
        return display_value(result.kinds.get(name, "unspecified"), value, units)

    return ["how sure (each parameter alone, the others at the optimum; ends confirmed by simulating the lap "
            "there):"] + band_lines(conf, show)


def stop_lines(stops: dict) -> list[str]:
    """The time the optimum spends on each bump and droop stop (a line per stop that it
    touches; one line saying none does)."""
    if not stops:
        return []
    on = {k: v for k, v in stops.items() if v.get("bump_pct", 0) > 0 or v.get("rebound_pct", 0) > 0}
    if not on:
        return [f"stops: the optimum never touches its {len(stops)} bump/droop stops"]
    return [f"ON THE STOPS {k}: bump {v.get('bump_pct', 0):.2f} %, droop {v.get('rebound_pct', 0):.2f} % of the "
            f"lap, up to {v['max_force_N']:.0f} N: the optimum leans on them" for k, v in on.items()]


def mode_lines(modes: dict) -> list[str]:
    """The optimum's modes as table lines: frequency and damping ratio at the dampers' low- and
    high-speed slopes, then each locked mode (damping ratio past twice critical), the damped
    modes that still oscillate with their strain energy split, and their flags (riding on the
    tyres, nearly undamped)."""
    if not modes:
        return []
    if modes.get("error"):
        return [f"modes: none ({modes['error']})"]

    def z(v):
        return "-" if v is None else f"{v:.2f}"

    out = ["modes at the optimum (damping ratio at the dampers' low / high-speed slopes"
           + (", raw units: not physical" if modes.get("raw_units") else "") + "):"]
    for m in modes["modes"]:
        out.append(f"  {m['label']:<46} {m['freq_hz']:>7.2f} Hz  zeta {z(m['damping_ratio_low_speed']):>5} / "
                   f"{z(m['damping_ratio_high_speed']):>5}")
    out.extend(f"LOCKED: {x}" for x in modes.get("locked", ()))
    damped = modes.get("damped") or {}
    from damper_casadi.analysis.modes import same_modes

    same = "high_speed" in damped and same_modes(damped["low_speed"], damped["high_speed"])
    for key, where in (("low_speed", "low- and high" if same else "low"), ("high_speed", "high")):
        if key == "high_speed" and same:
            continue
        rows = [r for r in damped.get(key, ()) if r["oscillates"]]
        if rows:
            out.append(f"damped modes at the {where}-speed slopes that still oscillate (natural frequency, damping "
                       f"ratio, strain energy in the suspension's springs / the tyres):")
            out.extend(f"  {r['label']:<46} {r['freq_hz']:>7.2f} Hz  zeta {z(r['damping_ratio']):>5}  "
                       + ("" if r["suspension_share"] is None else
                          f"{100 * r['suspension_share']:3.0f} % / {100 * (1 - r['suspension_share']):3.0f} %")
                       for r in rows)
    out.extend(modes.get("flags", ()))
    return out


def run_pipeline(
    out_dir: str | Path | None = None,
    quick: bool = False,
    lap_file: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    stages: tuple = STAGES,
    compiled: bool | None = None,
    units: str | None = None,
    params: str | Path | None = None,
    sets: dict | None = None,
    dt: str | None = None,
    resume: bool = False,
    confidence: bool = True,
) -> dict:
    """The thesis's method end to end (what ``damper-casadi run`` does).

    Parameters
    ----------
    out_dir : str or Path, optional
        Where to write the report and each stage's files.
    quick : bool
        Every stage on its problem's short lap.
    lap_file : str or Path, optional
        A lap CSV replacing every stage's lap.
    progress : callable, optional
        Called with one line per step.
    stages : tuple of str
        The stages to run, in order (each warm-starts from the one before where it can).
    compiled : bool, optional
        The FitProblems' ``compiled`` option.
    units : {"si", "us"}, optional
        The unit system of the tables.
    params : str or Path, optional
        A parameter set (bundled name or TOML file) replacing every stage's.
    sets : dict, optional
        ``{name: "value unit"}`` (the command line's ``--set``): fixed parameters of every stage
        whose model has them (a name no stage has, or one a stage fits, is an error).
    dt : str, optional
        The step of every stage (the command line's ``--dt``: ``"auto"``, the bundled problems'
        own, or a fixed time with its unit).
    resume : bool
        Go on from an interrupted run in ``out_dir``: its finished stages are kept (and warm-start
        the next ones), the rest solved; its settings must be these.
    confidence : bool
        Each fitting stage's bands within 0.1 % and 1 % of its optimum (``run --no-confidence``:
        False, the stages without them).

    Returns
    -------
    dict
        ``{"stages": [...], "results": {name: FitResult}, "tire": TireOptimum}``.

    With ``out_dir``, writes ``report.json`` and, per stage, its result file ``<stage>.json``
    (what ``solve --out`` writes), a plot, a damper table and ``<stage>_trajectory.csv`` (the
    lap at the optimum) there,
    all at once when the run is done (an interrupted or failed run changes nothing there).
    """
    say = progress or (lambda s: None)
    final = Path(out_dir) if out_dir is not None else None
    variants = _checked_run(final, stages, lap_file, params, sets, say, dt)
    if final is None:
        if resume:
            raise DamperCasadiError("--resume goes on from an interrupted run's --out folder: give --out DIR")
        try:
            return _run_stages(None, quick, lap_file, say, stages, compiled, units, variants,
                               confidence=confidence)
        except KeyboardInterrupt:
            from damper_casadi import interrupt

            interrupt.request()
            raise interrupt.Interrupted("interrupted: nothing was written (no --out); give --out DIR to keep the "
                                        "finished stages, and --resume to go on from them") from None
    import shutil
    import tempfile

    from damper_casadi import interrupt
    from damper_casadi.textfile import place_staged

    settings = _run_settings(quick, lap_file, variants)
    done = _resumable(final, settings, stages) if resume else {}
    final.mkdir(parents=True, exist_ok=True)
    # every output is written into a staging folder and moved into place when the run is done:
    # a failed run leaves the folder as it was (no old report beside new plots); an interrupted
    # one places the stages that finished, with a report that says so (--resume goes on from it)
    stage_dir = Path(tempfile.mkdtemp(prefix=".run_", dir=final))
    rows: list = []
    try:
        try:
            result = _run_stages(stage_dir, quick, lap_file, say, stages, compiled, units, variants, rows, done,
                                 confidence=confidence)
        except KeyboardInterrupt:
            interrupt.request()
            raise _keep_interrupted(stage_dir, final, rows, settings, stages) from None
        place_staged(stage_dir, final, "run", DamperCasadiError)
    finally:
        shutil.rmtree(stage_dir, ignore_errors=True)
    return result


def _checked_run(final, stages, lap_file, params, sets, say, dt) -> dict:
    """Everything a run reads, checked before any stage runs or writes (the output folder, the
    stages, the lap, ``--params``/``--set``/``--dt``): each stage's problem spec."""
    if final is not None and final.exists() and not final.is_dir():
        raise DamperCasadiError(f"output '{final}' exists and is not a directory")
    bad = [s for s in stages if s not in STAGES]
    if bad:
        raise DamperCasadiError(f"unknown stage(s) {', '.join(bad)}; stages: {', '.join(STAGES)}")
    if lap_file is not None:
        from damper_casadi.inputs import Lap
        from damper_casadi.plausibility import warn_implausible_lap

        warn_implausible_lap(Lap.from_csv(lap_file))
    return stage_variants(stages, params, sets, say, dt)


def _keep_interrupted(stage_dir: Path, final: Path, rows: list, settings: dict, stages):
    """After Ctrl-C: the stages that finished moved into ``final`` with a report that says
    ``interrupted`` (nothing when no fitting stage finished); the Interrupted to raise."""
    from damper_casadi import interrupt
    from damper_casadi.inputs.lap import write_atomic
    from damper_casadi.textfile import place_staged

    finished = [r["name"] for r in rows if r["name"] != "tire_objective"]
    if not finished:  # nothing to go on from: the folder stays as it was
        return interrupt.Interrupted(f"interrupted before any fitting stage finished: {final}/ is as it was")
    write_atomic(stage_dir / "report.json", json.dumps({"stages": rows, **settings, "interrupted": True}, indent=2))
    place_staged(stage_dir, final, "run", DamperCasadiError)
    return interrupt.Interrupted(
        f"interrupted after {len(finished)} of {len([s for s in stages if s != 'tire_objective'])} fitting "
        f"stage(s): {', '.join(finished)} kept in {final}/ (report.json says 'interrupted'); run the same command "
        f"with --resume to solve the rest")


def _run_settings(quick, lap_file, variants) -> dict:
    """What a run's results depend on beside the problem files: a resumed run must match them."""
    vs = list((variants or {}).values())
    return {"quick": bool(quick), "lap_file": str(lap_file) if lap_file else None,
            "params": next((v.params for v in vs), None),
            "sets": {k: v for sp in vs for k, v in sp.overrides.items()},
            "dt": sorted({"auto" if v.dt_auto else repr(v.dt) for v in vs})}


def _resumable(final: Path, settings: dict, stages) -> dict:
    """``--resume``: the stages an interrupted run in ``final`` finished, ``{stage: (row, result)}``
    (the result as its file holds it: no trajectories). Refused, naming what differs, where the
    folder holds no interrupted run or one with other settings."""
    from damper_casadi.fit.result import FitResult

    report_path = final / "report.json"
    if not report_path.is_file():
        raise DamperCasadiError(f"--resume: '{final}' holds no report.json of an interrupted run; run without "
                                f"--resume")
    try:
        report = json.loads(report_path.read_text())
    except (OSError, ValueError) as e:
        raise DamperCasadiError(f"--resume: '{report_path}' cannot be read ({e}); run without --resume") from None
    differ = [k for k in settings if report.get(k) != settings[k]]
    if differ:
        raise DamperCasadiError(f"--resume: the run in '{final}' was made with other {', '.join(differ)} "
                                f"({', '.join(f'{k} = {report.get(k)!r}' for k in differ)}); give the same options, "
                                f"or run without --resume")
    done = {}
    for row in report.get("stages", []):
        name = row.get("name")
        path = final / f"{name}.json"
        if name not in stages or name == "tire_objective" or not row.get("success") or not path.is_file():
            continue
        done[name] = (row, FitResult.from_dict(json.loads(path.read_text()), f"--resume: '{path}'"))
    return done


def _throttled(say: Callable[[str], None], every_s: float = 2.0) -> Callable[[str], None]:
    """``say`` at most once per ``every_s`` seconds (Ipopt's iterations during a long stage)."""
    last = [time.perf_counter()]

    def report(msg: str) -> None:
        now = time.perf_counter()
        if now - last[0] >= every_s:
            last[0] = now
            say("      " + msg)

    return report


def stage_variants(stages, params=None, sets=None, say=None, dt=None) -> dict:
    """Each fitting stage's problem spec with ``params`` (a parameter set for every stage),
    the ``--set`` values its model has and the step ``dt`` (``--dt``): ``{stage: ProblemSpec}``. Raises ParameterError for a
    set that does not load, a name no stage's model has, or one a stage fits."""
    import dataclasses

    from damper_casadi.catalog import parameter_specs
    from damper_casadi.errors import ParameterError
    from damper_casadi.fit.problem_file import load_problem_spec, parameter_overrides, with_overrides, with_step

    out, used = {}, set()
    for stage in stages:
        if stage == "tire_objective":
            continue
        spec = load_problem_spec(stage)
        if params is not None:
            from damper_casadi.catalog import Model

            spec = dataclasses.replace(spec, params=str(params))
            Model.cached(spec.model, params=spec.params, **spec.options)  # loads, or says why not
        mine = {k: v for k, v in (sets or {}).items() if k in parameter_specs(spec.model)}
        out[stage] = with_step(with_overrides(spec, parameter_overrides(spec, mine, spec.params)), dt)
        used |= set(mine)
    unused = sorted(set(sets or {}) - used)
    if unused:
        raise ParameterError(f"--set {', '.join(unused)}: no stage's model has such a parameter (stages: "
                             f"{', '.join(s for s in stages if s != 'tire_objective')})")
    if sets and say is not None:
        for k, v in sets.items():
            say(f"--set {k} = {v} in stage(s) {', '.join(s for s, sp in out.items() if k in sp.overrides)}")
    return out


#: the longest a stage waits for its background build before building itself [s]
PREFETCH_WAIT_S = 300.0


def _prefetch(recipe) -> None:
    """In a child process: build a stage's problem, simulate its start and build its NLP, so
    that the libraries they compile are in the build cache when the stage comes (nothing is
    solved or printed)."""
    import contextlib
    import os
    import warnings

    from damper_casadi import interrupt
    from damper_casadi.fit.transcription import Transcription

    interrupt.ignore_in_worker()  # Ctrl-C: the run terminates this process
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
        warnings.simplefilter("ignore")
        problem = recipe.build()
        problem.simulate()  # the start's simulation: its compiled library
        Transcription(problem)  # the NLP's compiled sweeps (the stage checks its step itself when it comes)


def _prefetch_in_order(recipes) -> None:
    """In a child process: :func:`_prefetch` each stage in turn (the full run's later stages), at
    the lowest priority: on a warm cache it only repeats the stages' symbolic work and step
    checks, which must not slow the run (at normal priority a warm run took 85 s against 76 s)."""
    import os

    if hasattr(os, "nice"):
        try:
            os.nice(19)
        except OSError:
            pass
    for recipe in recipes:
        _prefetch(recipe)


#: the key of the full run's one background build in :func:`_start_prefetches`' result (no
#: stage waits for it: the build cache's lock makes a stage that reaches a library being built
#: wait for that library alone, then load it)
IN_ORDER = "(later stages, in order)"


def _costly_on_the_quick_lap(spec) -> bool:
    """Whether a stage's fit compiles sweeps on the quick lap worth building ahead: an exact
    Hessian's second-order sweeps (``compile = "always"``); an L-BFGS or Gauss-Newton sweep
    builds at ``-O0`` in 2-3 s within its stage (a process for each of them as well slowed a
    warm quick run from 23 to 30 s on two cores)."""
    return spec.compile == "always" and (spec.quick_hessian or spec.hessian) == "exact"


def _start_prefetches(stages, variants, quick, lap_file, compiled) -> dict:
    """Background builds of later stages' compiled libraries, started now so that their C
    compiles on the other core while the first stages solve. On the quick lap a process per
    later stage whose fit compiles costly sweeps though the lap is short (``[solver] compile =
    "always"`` with the exact Hessian: the grip stage; :func:`_costly_on_the_quick_lap`),
    ``{stage: process}``, which that stage waits for; on the built-in full lap (every full-car stage compiles) one process that builds the stages
    after the first two fits in order, under :data:`IN_ORDER`, at the lowest priority (cold ``run``:
    114 s -> 92 s, warm 76 s either way).
    None where no compiler is found, ``compiled`` is False or a stage's spec is not its problem
    file's plus ``--set`` values."""
    if compiled is False or (not quick and lap_file is not None):
        return {}  # (a lap of the user's own may be too short for the stages to compile at all)
    from damper_casadi.compiled.build import have_compiler
    from damper_casadi.fit.problem_file import load_problem_spec

    wanted = []
    fits = [s for s in stages if s != "tire_objective"]
    for stage in (stages[1:] if quick else fits[2:]):  # the first stages would wait for it at once
        spec = (variants or {}).get(stage)
        if spec is None or spec.params != load_problem_spec(stage).params:
            continue
        if spec.compile == "never" or (quick and not _costly_on_the_quick_lap(spec)):
            continue  # (the full lap compiles on "auto")
        wanted.append((stage, spec))
    if not wanted or not have_compiler():
        return {}
    import multiprocessing

    from damper_casadi import interrupt
    from damper_casadi.studies.batch import ProblemRecipe

    ctx = multiprocessing.get_context("spawn")
    recipes = {stage: ProblemRecipe(stage, lap_file=str(lap_file) if lap_file else None, quick=quick,
                                    overrides=tuple(sorted(spec.overrides.items())), compiled=compiled,
                                    dt="auto" if spec.dt_auto else f"{spec.dt!r} s")
               for stage, spec in wanted}
    if not quick:
        proc = ctx.Process(target=_prefetch_in_order, args=(list(recipes.values()),), daemon=True,
                           name="prefetch-later-stages")
        with interrupt.children_ignore_sigint():  # Ctrl-C: the run terminates it
            proc.start()
        return {IN_ORDER: proc}
    procs = {}
    for stage, recipe in recipes.items():
        proc = ctx.Process(target=_prefetch, args=(recipe,), daemon=True, name=f"prefetch-{stage}")
        with interrupt.children_ignore_sigint():
            proc.start()
        procs[stage] = proc
    return procs


def _plot_result(res, path, units) -> None:
    """A stage's figure (in the plotting process)."""
    from damper_casadi.plotting import _plt

    _plt().close(res.plot(path, units=units))


def _plot_tire(tire, path) -> None:
    """The tyre objective's figure (in the plotting process)."""
    from damper_casadi.fit.tire import plot_tire_objective
    from damper_casadi.plotting import _plt

    _plt().close(plot_tire_objective(tire, path))


def _lower_priority() -> None:
    import os

    from damper_casadi import interrupt

    interrupt.ignore_in_worker()  # Ctrl-C is the run's to act on: it waits for the figures it kept

    try:
        os.nice(10)
    except (AttributeError, OSError):  # no nice on this platform: the same priority
        pass


def _warm_matplotlib() -> None:
    from damper_casadi.plotting import _plt

    _plt()


class _Plotter:
    """The stages' figures drawn in one worker process while the next stages solve (drawing
    and saving a stage's figure takes about a second, of which the solver needs none); inline
    where no worker can be started. :meth:`finish` waits for every figure and reports the first
    that failed."""

    def __init__(self, enabled: bool):
        self.pool = None
        self.jobs: list = []
        if enabled:
            try:
                import multiprocessing
                from concurrent.futures import ProcessPoolExecutor

                from damper_casadi import interrupt

                # at a lower priority than the solves and the background builds of later stages'
                # C (the figures can wait for an idle core; the run waits for them at its end)
                self.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_lower_priority)
                with interrupt.children_ignore_sigint():  # its worker starts at the first submission
                    self.pool.submit(_warm_matplotlib)   # its imports while the first stage solves
            except (OSError, ImportError):
                self.pool = None

    def submit(self, path, fn, *args) -> None:
        if self.pool is None:
            fn(*args)
        else:
            self.jobs.append((path, self.pool.submit(fn, *args)))

    def finish(self) -> None:
        try:
            for path, job in self.jobs:
                try:
                    job.result()
                except DamperCasadiError:
                    raise
                except Exception as e:  # the figure's own error, named by its file
                    raise DamperCasadiError(f"plot {path}: {type(e).__name__}: {e}") from None
        finally:
            self.close()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def _run_stages(out, quick, lap_file, say, stages, compiled, units=None, variants=None, rows=None,
                done=None, confidence=True) -> dict:
    prefetch = _start_prefetches(stages, variants, quick, lap_file, compiled)
    plotter = _Plotter(out is not None)
    try:
        result = _stages(out, quick, lap_file, say, stages, compiled, units, variants, prefetch, plotter,
                         [] if rows is None else rows, done or {}, confidence)
        plotter.finish()
        return result
    except KeyboardInterrupt:
        from damper_casadi import interrupt

        interrupt.request()
        try:  # the finished stages' figures (a second each), so that what is kept is whole
            plotter.finish()
        except DamperCasadiError:
            pass
        raise
    finally:
        plotter.close()
        for proc in prefetch.values():
            if proc.is_alive():
                proc.terminate()
            proc.join(5)


def _stages(out, quick, lap_file, say, stages, compiled, units, variants, prefetch, plotter, rows, done,
            confidence=True) -> dict:
    from damper_casadi import interrupt
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec
    from damper_casadi.fit.tire import tire_optimum

    results: dict = {}
    tire = None
    for i, stage in enumerate(stages, 1):
        interrupt.check("the run")
        t0 = time.perf_counter()
        if stage in done:  # --resume: solved by the interrupted run, its files in place
            row, kept = done[stage]
            rows.append(row)
            results[stage] = kept
            say(f"[{i}/{len(stages)}] {stage}: kept from the interrupted run ({row['status']})")
            continue
        say(f"[{i}/{len(stages)}] {stage} ...")
        proc = prefetch.get(stage)
        if proc is not None and proc.is_alive():
            say("    waiting for its compiled sweeps (built in the background since the run began)")
            proc.join(PREFETCH_WAIT_S)
            if proc.is_alive():  # something is wrong there: the stage builds them itself
                proc.terminate()
                say(f"    the background build took over {PREFETCH_WAIT_S:g} s: stopped, building here")
        if stage == "tire_objective":
            tire = tire_optimum()
            wall = time.perf_counter() - t0
            rows.append({"name": stage, "success": tire.success, "status": tire.status,
                         "objective": 0.0, "lateral_g": tire.lateral_g,
                         "params": {"alpha_f_deg": tire.alpha_f_deg, "alpha_r_deg": tire.alpha_r_deg,
                                    "dW_front_N": tire.dW_front_N, "dW_rear_N": tire.dW_rear_N},
                         "iterations": tire.iterations, "wall_s": wall})
            say(f"    {tire.lateral_g:.4f} g at alpha_f {tire.alpha_f_deg:.2f} deg, alpha_r {tire.alpha_r_deg:.2f} deg, "
                f"load transfer {tire.dW_front_N:.3g} / {tire.dW_rear_N:.3g} N")
            if out is not None:
                plotter.submit(out / "tire_objective.png", _plot_tire, tire, out / "tire_objective.png")
            continue
        spec = (variants or {}).get(stage) or load_problem_spec(stage)
        warm, fixed = _warm_start(stage, results)
        fixed = {**fixed, **spec.overrides}  # --set wins over the values a stage carries from another
        problem = build_problem(spec, lap_file=lap_file, quick=quick, warm=warm, fixed_extra=fixed,
                                compiled=compiled).checked()
        say(f"    {spec.description}; lap {problem.lap.name}, {problem.lap.duration:.1f} s at "
            f"{problem.lap.dt * 1000:.3g} ms")
        res = problem.solve(progress=_throttled(say))
        if confidence:
            from damper_casadi.fit.confidence import attach_confidence

            attach_confidence(problem, res)
        results[stage] = res
        rows.append({"name": stage, "success": res.success, "status": res.status,
                     "objective": res.objective, "objective_label": res.objective_output,
                     "objective_unit": res.objective_unit, "initial_objective": res.initial_objective,
                     "terms": dict(res.terms), "initial_terms": dict(res.initial_terms),
                     "params": dict(res.params), "polished": "polish" in res.options, "kinds": dict(res.kinds),
                     "on_bounds": dict(res.on_bounds), "bound_pressure": dict(res.bound_pressure),
                     "locked_modes": list((res.modes or {}).get("locked", ())),
                     "mode_flags": list((res.modes or {}).get("flags", ())),
                     "convention": res.provenance.get("convention"),
                     "step_warning": res.step_check.get("warning"),
                     "iterations": res.iterations, "wall_s": res.wall_s})
        for line in stage_table(res, units).splitlines():
            say("    " + line)
        if out is not None:
            # the stage's files, as 'solve --out' writes them (the figure drawn in the background)
            no_table = res.write_files(out, stage, problem.model, units, plot=lambda path, r=res: plotter.submit(
                path, _plot_result, r, path, units), draw=plotter.submit)["no_table"]
            if no_table and res.dampers:
                say(f"    no dyno table for {stage}: {no_table}")
    report = {"stages": rows, **_run_settings(quick, lap_file, variants)}
    if out is not None:
        from damper_casadi.inputs.lap import write_atomic

        write_atomic(out / "report.json", json.dumps(report, indent=2))
    return {"stages": rows, "results": results, "tire": tire, "report": report}
