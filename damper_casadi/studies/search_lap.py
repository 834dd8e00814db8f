"""Topology search, the lap stage: the short list fitted by the lap problem's NLP, in
parallel and journalled, ranked; see :mod:`damper_casadi.studies.topology_search`."""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from damper_casadi.studies.results import SearchResult
from damper_casadi.studies.search_file import MEASURES, Candidate, SearchSpec, _is_strut_spring, _sibling, load_search
from damper_casadi.studies.search_screen import _lap_options, candidate_model, run_screen, screen_workers

# --- the lap fit of the short list ---------------------------------------------------------


@dataclass(frozen=True)
class LapTask:
    """One short-list fit (picklable: the worker reads the search and problem files again)."""

    key: str
    search: str
    overrides: tuple
    networks: str
    label: str
    screen_params: tuple
    quick: bool
    lap_file: str | None
    starts: int


def lap_box(spec: SearchSpec, ps) -> dict:
    """The one box every lap fit of a search takes its bounds from, the conventional strut's
    included: kind -> ``(lower, upper, where)``, the search's ``[bounds]`` where it gives the
    kind, else the lap problem's (the span of its free parameters of that kind), else the
    search's default."""
    from damper_casadi.catalog import resolve_model
    from damper_casadi.studies.search_file import BOUND_KINDS

    kinds = {n: s.kind for n, s in resolve_model(spec.model).parameters.items()}
    box = {}
    for kind in BOUND_KINDS:
        own = [(lo, hi) for n, (lo, hi, _) in ps.free.items() if kinds.get(n) == kind]
        if kind in spec.bounds_given:
            box[kind] = (*spec.bounds[kind], "the search's [bounds]")
        elif own:
            box[kind] = (min(lo for lo, _ in own), max(hi for _, hi in own), "the lap problem's")
        else:
            box[kind] = (*spec.bounds[kind], "the search's default")
    return box


def lap_problem(spec: SearchSpec, cand: Candidate, screen_params: dict, quick: bool, lap_file=None):
    """The lap problem of ``cand``: the short list's problem file with the candidate's car, its
    free parameters in the search's one box (:func:`lap_box`)."""
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    ps = load_problem_spec(spec.problem)
    box = lap_box(spec, ps)
    damper, extra = _lap_options(ps)
    model, _ = candidate_model(dataclasses.replace(spec, node_mass=spec.lap_node), cand, damper=damper,
                               extra_options=extra)
    terms = getattr(ps.objective, "terms", None) or ()
    static = any(getattr(t, "static_reference", False) for t in terms)
    vals = dict(model.values)
    used = set(vals)
    free = {}
    start = {}
    for name in used:
        kind = model.kind(name)
        if name in ps.free:
            lo, hi, ini = ps.free[name]
            if kind in box:  # every candidate in one box, the conventional one too
                lo, hi = box[kind][:2]
                ini = None if ini is None else min(max(ini, lo), hi)
            free[name] = (lo, hi, ini)
        elif kind in ("damping", "inertance") or (kind == "stiffness" and _is_strut_spring(name) and not static):
            lo, hi = box[kind][:2]
            free[name] = (lo, hi, None)
    fixed = {k: v for k, v in ps.fixed.items() if k in used and k not in free}
    # anti-roll bars keep the screen's stiffness, and so do a strut's springs under a term
    # measured from the static equilibrium (grip, road holding, travel refuse them free: they
    # move it)
    held = {k: float(v) for k, v in screen_params.items() if k in used and k not in free and
            (model.kind(k) == "torsional_stiffness" or (model.kind(k) == "stiffness" and _is_strut_spring(k)))}
    fixed.update(held)
    for name in used:  # a second damper's or a heave element's knee velocity: the axle damper's
        if model.kind(name) == "velocity" and name not in fixed and name not in free and _sibling(name, fixed):
            fixed[name] = fixed[_sibling(name, fixed)]
    for name, (lo, hi, _) in free.items():
        v = _screen_value(name, screen_params)
        if v is not None:
            start[name] = min(max(v, lo), hi)
    spec2 = dataclasses.replace(ps, free=free, fixed=fixed, name=f"{ps.name}_search")
    prob = build_problem(spec2, lap_file=lap_file, quick=quick, warm=start, model=model)
    prob.origin["held_at_screen"] = held
    return prob


def _screen_value(name: str, screen: dict):
    """The screen's value for a lap parameter: itself, or a knee law's slope from the linear ``c``."""
    import re

    if name in screen:
        return screen[name]
    m = re.fullmatch(r"c[12](.*?)(_bump|_reb)?", name) or re.fullmatch(r"c(.*?)_[0-9]", name)
    if m:
        return screen.get(f"c{m.group(1)}")
    return None


def solve_lap_task(task: LapTask) -> dict:
    from damper_casadi.studies.batch import _timed_row

    def work():
        spec = load_search(task.search, networks=task.networks, sets=dict(task.overrides))
        cand = next(c for c in spec.candidates() if c.label == task.label)
        prob = lap_problem(spec, cand, dict(task.screen_params), task.quick, task.lap_file)
        res = prob.solve()
        best = res
        multi = {}
        if task.starts:
            from damper_casadi.studies.multistart import multistart_problem

            ms = multistart_problem(prob, task.starts)
            b = ms.best
            multi = {"starts": len(ms.starts), "optima": len(ms.optima), "initial_reaches_best": ms.initial_reaches_best}
            if b is not None and b.get("success") and (not res.success or
                                                      res.objective_sense * (b["objective"] - res.objective) < 0):
                prob2 = dataclasses.replace(prob.checked(), free=tuple(dataclasses.replace(f, initial=b["params"][f.name])
                                                             for f in prob.free))
                best = prob2.solve()
        return {"success": bool(best.success), "status": best.status, "objective": float(best.objective),
                "objective_label": best.objective_output, "objective_unit": best.objective_unit,
                "objective_sense": int(best.objective_sense),
                "params": {k: float(v) for k, v in best.params.items()},
                "units": {k: prob.model.unit(k) for k in best.params},
                "bounds": {f.name: [f.lower, f.upper] for f in prob.free},
                "held": dict(prob.origin.get("held_at_screen", {})),
                "at_bound": dict(best.on_bounds),
                "iterations": int(best.iterations), "multistart": multi, "error": ""}

    return _timed_row(task.key, {"network": task.label}, work)


def screen_bounds(spec: SearchSpec, screen: list[dict], say) -> dict:
    """The bound no passive strut can beat, beside the screen's rows
    (:mod:`damper_casadi.studies.search_bounds`); a bound that cannot be had says why."""
    conv = next(r for r in screen if r["conventional"])
    return _with_passive_share(_bounds_of(spec, conv, say), screen)


def _bounds_of(spec: SearchSpec, conv_row: dict, say) -> dict:
    """The active and semi-active bounds from the conventional strut's screen row alone."""
    from damper_casadi.errors import DamperCasadiError
    from damper_casadi.studies.search_bounds import active_bound_of, semi_active_bound

    out = {}
    for key, fn in (("active", lambda: active_bound_of(spec, conv_row, say)),
                    ("semi_active", lambda: semi_active_bound(spec, [conv_row], say))):
        try:
            out[key] = fn()
        except (DamperCasadiError, np.linalg.LinAlgError) as e:
            say(f"bound {key.replace('_', '-')}: not computed ({e})")
            out[key] = {"error": str(e)}
    return out


def _with_passive_share(bounds: dict, screen: list[dict]) -> dict:
    from damper_casadi.studies.search_bounds import passive_share

    if "error" not in bounds["active"]:
        bounds["active"] = passive_share(bounds["active"], screen)
    return bounds


class _BackgroundBounds:
    """The bounds computed in a thread of this process while worker processes screen the
    candidates: they need only the conventional strut's screen optimum, the first task's (on
    the full car's 2-2-2 screen they took 9 s after it). :meth:`start` is given that row;
    :meth:`result` waits for them (or computes them here if the screen ran in this process)."""

    def __init__(self, spec: SearchSpec, say):
        self.spec, self.say = spec, say
        self.thread: threading.Thread | None = None
        self.out: dict | None = None
        self.error: BaseException | None = None

    def start(self, conv_row: dict) -> None:
        if self.thread is None:
            self.thread = threading.Thread(target=self._run, args=(dict(conv_row),), daemon=True,
                                           name="search bounds")
            self.thread.start()

    def _run(self, conv_row: dict) -> None:
        try:
            self.out = _bounds_of(self.spec, conv_row, self.say)
        except BaseException as e:   # (re-raised in the caller's thread by result())
            self.error = e

    def result(self, screen: list[dict]) -> dict:
        if self.thread is None:
            return screen_bounds(self.spec, screen, self.say)
        self.thread.join()
        if self.error is not None:
            raise self.error
        assert self.out is not None
        return _with_passive_share(self.out, screen)


def run_search(spec: SearchSpec, out_dir=None, backend: str = "processes", workers: int | None = None,
               dask_address: str | None = None, quick: bool = False, lap_file=None, resume: bool = False,
               progress=None, search_ref=None) -> dict:
    """The screen, then the short list's lap fits; the ranked report (see :func:`write_outputs`)."""
    from damper_casadi.studies.batch import shared_pool

    with shared_pool():  # one pool of workers (processes) for the screen and the lap fits after it
        return _screened_and_fitted(spec, out_dir, backend, workers, dask_address, quick, lap_file, resume,
                                    progress, search_ref)


def _screened_and_fitted(spec, out_dir, backend, workers, dask_address, quick, lap_file, resume, progress,
                         search_ref) -> dict:
    """:func:`run_search`'s screen and lap fits."""
    from damper_casadi.studies import journal
    from damper_casadi.studies.batch import run_tasks

    say = progress or (lambda s: None)
    bounds = _BackgroundBounds(spec, say)
    screen = run_screen(spec, say, workers=screen_workers(backend, workers), on_conventional=bounds.start)
    report = {"search": spec.name, "description": spec.description, "model": spec.model, "params": spec.params,
              "measure": spec.measure, "measure_label": spec.measure_label, "weighting": spec.weighting,
              "measure_unit": MEASURES[spec.measure][1], "road_class": spec.road_class, "speed_m_s": spec.speed,
              "node_mass_kg": spec.node_mass, "screen": screen, "bounds": bounds.result(screen),
              "lap": None}
    if spec.screen_only:
        return SearchResult(report)
    report["lap_node_mass_kg"] = spec.lap_node
    finite = [r for r in screen if math.isfinite(r["value"]) and not r["conventional"]]
    short = [next(r for r in screen if r["conventional"])] + finite[: spec.short_list]
    key_hash = spec.definition_hash() + ("-quick" if quick else "") + (f"-{lap_file}" if lap_file else "")
    tasks = [LapTask(key=f"{key_hash}:{r['network']}", search=str(search_ref or spec.path),
                     overrides=tuple(sorted(spec.overrides.items())), networks=",".join(n.text for n in spec.networks),
                     label=r["network"], screen_params=tuple(sorted(r["params"].items())), quick=quick,
                     lap_file=str(lap_file) if lap_file else None, starts=spec.lap_starts) for r in short]
    done = {}
    jpath = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        jpath = out / f"{spec.name}_search.jsonl"
        if resume:
            journal.repair(jpath)
            done = {k: v for k, v in journal.read_rows(jpath).items() if v.get("success")}
        elif jpath.exists():
            jpath.unlink()
    todo = [t for t in tasks if t.key not in done]
    if len(tasks) > len(todo):
        say(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} lap fits from {jpath}")
    say(f"lap fits of the short list ({len(todo)}): {', '.join(t.label for t in todo)}")

    def on_row(row):
        if jpath is not None:
            journal.append(jpath, row)
        obj = row.get("objective")
        say(f"lap   {row['network']:<28} {row.get('objective_label') or ''} = {obj:.6g} {row.get('objective_unit') or ''} "
            f"({row['status']}, {row.get('wall_s', float('nan')):.1f} s)")

    rows = run_tasks(todo, backend=backend, workers=workers, dask_address=dask_address, on_row=on_row,
                     fn=solve_lap_task, heartbeat=lambda line: say(f"lap fits: {line}")) if todo else []
    by_key = {**done, **{r["key"]: r for r in rows}}
    lap_rows = [by_key[t.key] for t in tasks]
    base = lap_rows[0]
    sense = base.get("objective_sense", 1) or 1
    for r in lap_rows:
        ok = r.get("success") and base.get("success")
        r["gain_pct"] = (100 * sense * (base["objective"] - r["objective"]) / abs(base["objective"])
                         if ok else float("nan"))
        r.setdefault("at_bound", {})  # the result's own on_bounds (within 0.1 % of a bound)
    ranked = sorted(lap_rows, key=lambda r: (not r.get("success"),
                                             sense * r["objective"] if r.get("success") else 0.0))
    for i, r in enumerate(ranked, 1):
        r["rank"] = i
    from damper_casadi.fit.problem_file import load_problem_spec
    from damper_casadi.studies.search_file import BOUND_UNITS

    box = lap_box(spec, load_problem_spec(spec.problem))
    report["lap"] = {"problem": spec.problem, "quick": quick, "rows": ranked,
                     "objective_label": base.get("objective_label"), "objective_unit": base.get("objective_unit"),
                     "box": {k: {"lower": lo, "upper": hi, "unit": BOUND_UNITS[k], "from": where}
                             for k, (lo, hi, where) in box.items()}}
    return SearchResult(report)
