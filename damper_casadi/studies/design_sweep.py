"""Design sweeps: the optimal damper across many cars, laps and roads.

A sweep file (TOML) names a problem and a grid, or a sample, over car parameters (any model
parameter, with units), laps and roads; every point builds its model and solves its damper
problem (optionally multi-start)::

    [sweep]
    name = "spring_rate"
    problem = "full7_linear"          # bundled name or a path (relative to this file)
    quick = false                     # the 1 s lap
    duration = "10 s"                 # optional: the first 10 s of the problem's lap
    starts = 1                        # > 1: multi-start at each point (Sobol, seed below)
    seed = 0

    [grid]                            # every combination
    kf = ["20 kN/m", "30 kN/m", "40 kN/m"]
    "road.class" = ["A", "B"]         # road table keys; "lap" = [lap CSV paths]
    # a linked dimension: each table sets several inputs together (here 3 points, not 9)
    springs = [{ kf = "20 kN/m", kr = "22 kN/m" }, { kf = "30 kN/m", kr = "33 kN/m" },
               { kf = "40 kN/m", kr = "44 kN/m" }]

    # or, instead of [grid]:
    [sample]                          # n Sobol points in the ranges
    n = 8
    seed = 1
    h = { lower = "0.25 m", upper = "0.35 m" }

Each finished point is appended to ``rows.jsonl`` in the output folder as it completes (so a
dead worker or an interrupted run loses no finished row); ``--resume`` solves only the points
missing from it or failed in it. The table ``sweep.csv`` (and ``sweep.parquet`` when pyarrow is
installed) has one row per point: inputs, optimal parameters, ||dW||, status, wall time.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError, ParameterError
from damper_casadi.studies.batch import objective_label, row_objective
from damper_casadi.textfile import check_keys, read_toml

ROAD_KEYS = ("road.class", "road.seed", "road.kind", "road.amplitude")


@dataclass(frozen=True)
class SweepSpec:
    path: Path
    name: str
    problem: str
    quick: bool
    duration: float | None
    starts: int
    seed: int
    points: tuple  # tuple of dicts: {dimension: value}
    dimensions: tuple
    units: dict
    kind: str = "grid"  # or "sample"
    axes: tuple = ()    # the grid's independent axes, each the inputs it sets (linked: several)
    overrides: tuple = ()  # (name, SI value) of --set: fixed parameters of every point


def _is_parameter(key: str) -> bool:
    """A swept input that is a model parameter (not a lap or a road setting)."""
    return key != "lap" and key not in ROAD_KEYS


def _parameter_spec(problem: str, key: str, path: Path):
    from damper_casadi.catalog import parameter_specs
    from damper_casadi.fit.problem_file import load_problem_spec

    spec = load_problem_spec(problem)
    specs = parameter_specs(spec.model)
    if key not in specs:
        raise ParameterError(f"sweep file '{path}': '{key}' is not a parameter of model '{spec.model}' nor one of "
                             f"lap, {', '.join(ROAD_KEYS)}; parameters: {', '.join(sorted(specs))}")
    return specs[key]


def _value(path: Path, problem: str, table: str, key: str, raw):
    """A grid value in SI (a parameter), a road setting, or a lap path."""
    from damper_casadi.params import parse_value

    if key == "lap":
        p = Path(str(raw))
        p = p if p.is_absolute() else (path.parent / p)
        if not p.exists():
            raise ParameterError(f"sweep file '{path}': [{table}] lap '{raw}' does not exist")
        return str(p)
    if key in ROAD_KEYS:
        if key == "road.seed":
            if not isinstance(raw, int):
                raise ParameterError(f"sweep file '{path}': [{table}] {key} = {raw!r} must be an integer")
        return raw
    spec = _parameter_spec(problem, key, path)
    return parse_value(path, table, key, raw, spec, "si")[0]


def load_sweep(ref: str | Path) -> SweepSpec:
    """Read and check a sweep file.

    Parameters
    ----------
    ref : str or Path
        A sweep TOML file (the README's "Sweep files" section lists every key).

    Returns
    -------
    SweepSpec

    Raises
    ------
    DamperCasadiError
        One clear error naming the file and key."""
    path = Path(ref)
    d = read_toml(path, "sweep file", ParameterError)
    check_keys(d, ("sweep", "grid", "sample"), f"sweep file '{path}'", ParameterError, "table(s)")
    name, problem, quick, duration, starts, seed = _sweep_table(path, d)
    if ("grid" in d) == ("sample" in d):
        raise ParameterError(f"sweep file '{path}': give exactly one of [grid] or [sample]")
    for t in ("grid", "sample"):
        if t in d and not isinstance(d[t], dict):
            raise ParameterError(f"sweep file '{path}': '{t}' must be a table ([{t}])")
    units: dict = {}
    dims, axes, points = (_grid_table if "grid" in d else _sample_table)(path, d, problem, units)
    return SweepSpec(path, name, problem, quick, duration, starts, seed, points, tuple(dims), units,
                     "grid" if "grid" in d else "sample", tuple(axes))


def _sweep_table(path: Path, d: dict):
    """[sweep]: ``(name, problem, quick, duration [s] or None, starts, seed)``; the problem file
    is read once here, so that its errors come first."""
    from damper_casadi.fit.problem_file import load_problem_spec

    sw = d.get("sweep")
    if not isinstance(sw, dict) or "problem" not in sw:
        raise ParameterError(f"sweep file '{path}': needs a [sweep] table with problem = \"...\"")
    check_keys(sw, ("name", "problem", "quick", "duration", "starts", "seed"), f"sweep file '{path}': [sweep]",
               ParameterError)

    def typed(key: str, kind: type, default, what: str):
        v = sw.get(key, default)
        if not (isinstance(v, kind) and not (kind is int and isinstance(v, bool))):
            raise ParameterError(f"sweep file '{path}': [sweep] {key} = {v!r} must be {what}")
        return v

    problem = typed("problem", str, None, "a problem name or file (a string)")
    name = typed("name", str, path.stem, "a string")
    quick = typed("quick", bool, False, "true or false")
    seed = typed("seed", int, 0, "an integer")
    if problem.endswith(".toml") and not Path(problem).is_absolute():
        problem = str(path.parent / problem)
    load_problem_spec(problem)  # fails early with the problem file's own message
    duration = None
    if "duration" in sw:
        from damper_casadi.params import ParamSpec, parse_value

        duration = parse_value(path, "sweep", "duration", sw["duration"], ParamSpec("duration", "time", "", "positive"),
                               "si")[0]
    starts = sw.get("starts", 1)
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ParameterError(f"sweep file '{path}': [sweep] starts = {starts!r} must be a positive integer")
    return name, problem, quick, duration, starts, seed


def _grid_table(path: Path, d: dict, problem: str, units: dict):
    """[grid]: every combination of its axes (a plain axis sets one input, a linked one, a
    list of tables, several together): ``(dims, axes, points)``; ``units`` gets each
    parameter's SI unit."""
    grid = d["grid"]
    if not grid:
        raise ParameterError(f"sweep file '{path}': [grid] is empty")
    dims: list = []
    values, axes = [], []
    for k, vs in grid.items():
        if not isinstance(vs, list) or not vs:
            raise ParameterError(f"sweep file '{path}': [grid] {k} must be a non-empty list")
        linked = [isinstance(v, dict) for v in vs]
        if any(linked) and not all(linked):
            raise ParameterError(f"sweep file '{path}': [grid] {k} mixes tables and values")
        tables = vs if all(linked) else [{k: v} for v in vs]
        keys = list(tables[0])
        if not keys or any(list(t) != keys for t in tables):
            raise ParameterError(f"sweep file '{path}': [grid] {k}: every table must set the same keys "
                                 f"({', '.join(keys) or 'none'}) in the same order")
        for key in keys:
            if key in dims:
                raise ParameterError(f"sweep file '{path}': [grid] {key} is swept twice")
            dims.append(key)
            if _is_parameter(key):
                units[key] = _parameter_spec(problem, key, path).si_unit
        values.append([{key: _value(path, problem, "grid", key, t[key]) for key in keys} for t in tables])
        axes.append(tuple(keys))
    points = tuple({key: val for part in combo for key, val in part.items()} for combo in itertools.product(*values))
    return dims, axes, points


def _sample_table(path: Path, d: dict, problem: str, units: dict):
    """[sample]: ``n`` scrambled-Sobol points in the ranges given: ``(dims, axes, points)``."""
    from damper_casadi.fit.problem import FreeParameter
    from damper_casadi.studies.multistart import sobol_starts

    sm = dict(d["sample"])
    n = sm.pop("n", None)
    sseed = sm.pop("seed", 0)
    if isinstance(sseed, bool) or not isinstance(sseed, int):
        raise ParameterError(f"sweep file '{path}': [sample] seed = {sseed!r} must be an integer")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"sweep file '{path}': [sample] n must be a positive integer")
    if not sm:
        raise ParameterError(f"sweep file '{path}': [sample] names no ranges (e.g. h = {{ lower = \"0.25 m\", "
                             "upper = \"0.35 m\" }})")
    free = []
    for k, rng in sm.items():
        if not isinstance(rng, dict) or set(rng) != {"lower", "upper"}:
            raise ParameterError(f"sweep file '{path}': [sample] {k} must be {{ lower = ..., upper = ... }}")
        lo = _value(path, problem, "sample", k, rng["lower"])
        hi = _value(path, problem, "sample", k, rng["upper"])
        if not lo < hi:
            raise ParameterError(f"sweep file '{path}': [sample] {k}: lower {lo:g} must be below upper {hi:g}")
        free.append(FreeParameter(k, lo, hi))
        units[k] = _parameter_spec(problem, k, path).si_unit
    dims = [f.name for f in free]
    return dims, [tuple(dims)], tuple(sobol_starts(free, n, sseed))


def point_key(point: dict) -> str:
    return json.dumps(point, sort_keys=True)


def recipe_of(spec: SweepSpec, point: dict):
    from damper_casadi.studies.batch import ProblemRecipe

    fixed = tuple(sorted((k, float(v)) for k, v in point.items() if _is_parameter(k)))
    road = tuple(sorted((k.split(".", 1)[1], v) for k, v in point.items() if k in ROAD_KEYS))
    # frozen: the problem file is read here, once, and the workers build from that spec
    return ProblemRecipe(spec.problem, lap_file=point.get("lap"), quick=spec.quick, duration=spec.duration,
                         fixed=fixed, road=road, overrides=tuple(spec.overrides)).frozen()


def read_journal(path: Path) -> dict:
    """Finished rows by point key (the last row of a key wins); a torn last line is skipped."""
    from damper_casadi.studies.journal import read_rows

    return read_rows(path)


def _append(path: Path, row: dict) -> None:
    from damper_casadi.studies.journal import append, repair

    repair(path)  # a torn tail from a killed run must not swallow this row
    append(path, row)


def run_sweep(spec: SweepSpec, out_dir: str | Path, backend: str = "processes", workers: int | None = None,
              dask_address: str | None = None, resume: bool = False, progress=None) -> dict:
    """Solve every point of a sweep and write ``sweep.csv``, ``sweep.json`` and the plot.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`load_sweep`.
    out_dir : str or Path
        The output folder; its ``rows.jsonl`` journal records each point as it finishes.
    backend : {"processes", "serial", "dask"}
    workers : int, optional
        Local processes (default: all cores).
    dask_address : str, optional
        A Dask scheduler (``tcp://host:8786``), or ``"local"``.
    resume : bool
        Solve only the points the journal lacks or records as failed (the journal must be of
        the same definition).
    progress : callable, optional
        Called with one line per finished point.

    Returns
    -------
    dict
        The summary written to ``sweep.json``.
    """
    from damper_casadi.studies.batch import Task, run_tasks
    from damper_casadi.studies.multistart import MultiStartTask, solve_multistart_task

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DamperCasadiError(f"--out '{out}' exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "rows.jsonl"
    if journal.exists() and not resume:
        old = read_journal(journal)
        if old:
            raise DamperCasadiError(f"'{out}' already holds a sweep ({len(old)} rows in {journal.name}); use --resume "
                                    "to finish it, or another --out")
    digest = definition_hash(spec)
    have = {k: r for k, r in read_journal(journal).items() if r.get("definition") == digest} if resume else {}
    stale = len(read_journal(journal)) - len(have) if resume else 0
    todo = []
    for i, pt in enumerate(spec.points):
        k = point_key(pt)
        if k in have and have[k].get("success"):
            continue
        echo = {"point": i, "inputs": pt}
        todo.append((k, recipe_of(spec, pt), echo))
    say = progress or (lambda m: None)
    say(f"sweep {spec.name}: {len(spec.points)} points of {spec.problem} over {', '.join(spec.dimensions)}; "
        f"{len(todo)} to solve" + (f" ({len(spec.points) - len(todo)} already done)" if resume else "")
        + f" on {backend}")
    if stale:
        say(f"{stale} journal row(s) were solved for another definition (the sweep or problem file, the model, "
            f"its parameters or a lap changed): solving those points again")
    count = [0]

    def on_row(row):
        count[0] += 1
        row["definition"] = digest
        _append(journal, row)
        say(f"[{count[0]}/{len(todo)}] point {row.get('point')}: {row['status']}, {row_objective(row)} "
            f"({row['wall_s']:.1f} s)")

    if spec.starts > 1:
        run_tasks([MultiStartTask(k, r, tuple(e.items()), spec.starts, spec.seed) for k, r, e in todo],
                  backend=backend, workers=workers, dask_address=dask_address, on_row=on_row,
                  fn=solve_multistart_task)
    else:
        run_tasks([Task(k, r, tuple(e.items())) for k, r, e in todo], backend=backend, workers=workers,
                  dask_address=dask_address, on_row=on_row)
    rows = {k: r for k, r in read_journal(journal).items() if r.get("definition") == digest}
    table = [rows.get(point_key(pt)) for pt in spec.points]
    return write_outputs(spec, out, table)


def definition_hash(spec: SweepSpec) -> str:
    """A hash of everything a sweep's rows depend on: the sweep file, the problem file and the
    contents of every file it reads (:func:`~damper_casadi.fit.problem_file.input_files`: a model
    file, the parameter file and its base chain, its lap, its .tir tyres), the laps it sweeps,
    and the package version -- so a resumed sweep never reuses a row solved for another
    definition."""
    import hashlib

    from damper_casadi._version import __version__
    from damper_casadi.fit.problem_file import content_digest, input_files, load_problem_spec, problem_path

    h = hashlib.sha256()

    def add(b: bytes) -> None:
        h.update(b)
        h.update(b"\0")

    add(Path(spec.path).read_bytes())
    add(problem_path(spec.problem).read_bytes())
    add(repr(tuple(sorted(spec.overrides))).encode())
    pspec = load_problem_spec(spec.problem)
    # the model file, the parameter file and its base chain, the problem's lap, its .tir tyres
    add(content_digest(input_files(pspec)))
    for pt in spec.points:
        lap = pt.get("lap")
        if isinstance(lap, str) and Path(lap).exists():
            add(Path(lap).read_bytes())
    add(__version__.encode())
    return h.hexdigest()[:16]


def table_rows(spec: SweepSpec, rows: list) -> tuple[list[str], list[list]]:
    """Header and rows of the sweep table (a missing point appears with status 'missing')."""
    free = []
    for r in rows:
        for k in (r or {}).get("params", {}):
            if k not in free:
                free.append(k)
    from damper_casadi.catalog import parameter_specs
    from damper_casadi.fit.problem_file import load_problem_spec

    pspecs = parameter_specs(load_problem_spec(spec.problem).model)
    dims = list(spec.dimensions)
    head = ["point"] + [f"{d} [{spec.units[d]}]" if d in spec.units else d for d in dims] + \
        [f"{k} [{pspecs[k].si_unit if k in pspecs else 'SI'}]" for k in free] + \
        ["objective", "success", "status", "iterations", "wall_s", "error"]
    out = []
    for i, (pt, r) in enumerate(zip(spec.points, rows)):
        r = r or {"status": "missing", "success": False, "params": {}, "objective": float("nan"),
                  "iterations": 0, "wall_s": float("nan"), "error": "not solved (run again with --resume)"}
        out.append([i] + [pt[d] for d in dims] + [r["params"].get(k, float("nan")) for k in free] +
                   [r["objective"], r["success"], r["status"], r.get("iterations", 0), r.get("wall_s"),
                    r.get("error", "")])
    return head, out


def write_outputs(spec: SweepSpec, out: Path, rows: list) -> dict:
    from damper_casadi.inputs.lap import write_atomic

    head, table = table_rows(spec, rows)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head)
    w.writerows(table)
    write_atomic(out / "sweep.csv", buf.getvalue())
    files = ["sweep.csv"]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        cols = {h: [r[i] for r in table] for i, h in enumerate(head)}
        tmp = out / ".sweep.parquet.tmp"
        pq.write_table(pa.table({k: [str(x) if isinstance(x, (dict, list)) else x for x in v]
                                 for k, v in cols.items()}), tmp)
        os.replace(tmp, out / "sweep.parquet")
        files.append("sweep.parquet")
    label = next((r.get("objective_label") for r in rows if r and r.get("objective_label")), objective_label())
    plot_sweep(spec, head, table, out / "sweep.png", label)
    files.append("sweep.png")
    ok = sum(1 for r in rows if r and r.get("success"))
    summary = {"name": spec.name, "problem": spec.problem, "points": len(spec.points), "succeeded": ok,
               "failed": len(spec.points) - ok, "dimensions": list(spec.dimensions), "out": str(out),
               "files": files, "objective_label": label,
               "rows": [{**dict(zip(head, r)), "objective_label": label} for r in table]}
    write_atomic(out / "sweep.json", json.dumps(summary, indent=2, default=str))
    from damper_casadi.studies.results import SweepResult

    return SweepResult(summary)


def plot_sweep(spec: SweepSpec, head: list, table: list, path: Path, label: str = "||dW|| [N]") -> None:
    """Optimal parameters and the objective (``label``) against one swept input, or a heat
    map of the objective for two."""
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    dims = list(spec.dimensions)
    i_obj = head.index("objective")
    first_free = 1 + len(dims)
    free_cols = list(range(first_free, head.index("objective")))
    numeric = [d for d in dims if all(isinstance(pt[d], (int, float)) for pt in spec.points)]
    ok = [r for r in table if r[head.index("success")] is True]
    heat = spec.kind == "grid" and len(spec.axes) == 2 and all(len(a) == 1 for a in spec.axes)
    if heat and len(numeric) == 2 and ok:
        xs = sorted({pt[dims[0]] for pt in spec.points})
        ys = sorted({pt[dims[1]] for pt in spec.points})
        fig, axes = plt.subplots(1, 1 + len(free_cols), figsize=(5 * (1 + len(free_cols)), 4), constrained_layout=True)
        axes = np.atleast_1d(axes)
        for ax, col, title in [(axes[0], i_obj, label)] + [(axes[k + 1], c, head[c])
                                                                   for k, c in enumerate(free_cols)]:
            Z = np.full((len(ys), len(xs)), np.nan)
            for r in ok:
                Z[ys.index(r[2]), xs.index(r[1])] = r[col]
            im = ax.pcolormesh(xs, ys, Z, shading="nearest")
            fig.colorbar(im, ax=ax)
            ax.set(xlabel=head[1], ylabel=head[2], title=title)
    else:
        x_dim = numeric[0] if numeric else None
        fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
        xs = [r[1 + dims.index(x_dim)] if x_dim else r[0] for r in table]
        order = np.argsort(xs)
        for c in free_cols:
            axes[0].plot(np.array(xs)[order], [table[k][c] for k in order], "o-", label=head[c])
        axes[0].set_ylabel("optimal value")
        axes[0].legend()
        axes[1].plot(np.array(xs)[order], [table[k][i_obj] for k in order], "o-")
        axes[1].set(ylabel=label, xlabel=head[1 + dims.index(x_dim)] if x_dim else "point")
        for ax in axes:
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"sweep {spec.name}: {spec.problem}")
    save_figure(fig, path)
    plt.close(fig)

