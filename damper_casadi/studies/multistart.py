"""Multi-start: Sobol starting points inside the bounds, each solved, local optima clustered.

The thesis found that "local minima are abundant" and restarted lsqnonlin by hand (Tables
5.1-5.5). Here the starts are a scrambled Sobol sequence in the box of the free parameters'
bounds (reproducible for a seed); two converged solves belong to the same local optimum when
their parameters, normalised by the bounds' widths, agree within :data:`SAME_OPTIMUM` (max
norm). Each optimum is reported with how many starts reached it (its basin count).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.studies.batch import ProblemRecipe, _timed_row, row_objective

SAME_OPTIMUM = 2e-3
#: two optima whose objectives agree this closely (relative) and whose midpoint is no higher
#: are one optimum along a flat valley: e.g. a knee damper with c1 = c2, whose knee velocity
#: then has no effect on anything
SAME_OBJECTIVE = 1e-7
#: the screen (``screen=True``, from SCREEN_FROM starts, on laps of at least SCREEN_MIN_LAP_S):
#: every Sobol start is solved on the lap's first SCREEN_FRACTION, the distinct optima found
#: there (clustered as the full solves are) are solved on the whole lap, each from its optimum
SCREEN_FROM = 4
SCREEN_FRACTION = 0.125
SCREEN_MIN_LAP_S = 8.0
#: the screen's window optima whose objectives agree this closely (relative), with no barrier
#: higher than this between them (at their midpoint), are one: an eighth of the lap does not
#: resolve them. full7_knee6's 16 starts find four window optima within 2.4e-5 of each other
#: (60,334.85 to 60,336.31 N), and the whole lap does not keep their order: solved on from
#: them they end at 156,914.88, 156,915.93 and 156,915.93 N, the best window optimum among the
#: 156,915.93 ones, and the start that found it ends at the best, 156,914.71 N, when solved
#: from its own start. One whole-lap solve serves them.
SCREEN_SAME_OBJECTIVE = 1e-4


def sobol_starts(free, n: int, seed: int = 0) -> list[dict]:
    """``n`` starting points (SI) inside the bounds of ``free`` (FreeParameter)."""
    import warnings

    import scipy.stats.qmc as qmc

    if n < 1:
        raise DamperCasadiError(f"--starts must be at least 1, got {n}")
    lo = np.array([f.lower for f in free], float)
    hi = np.array([f.upper for f in free], float)
    bad = [f.name for f, a, b in zip(free, lo, hi) if not (math.isfinite(a) and math.isfinite(b))]
    if bad:
        raise DamperCasadiError(f"multi-start needs finite bounds; {', '.join(bad)} has an infinite bound")
    eng = qmc.Sobol(d=len(free), scramble=True, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "balance properties" for n not a power of two
        u = eng.random(n)
    x = lo + u * (hi - lo)
    return [{f.name: float(v) for f, v in zip(free, row)} for row in x]


def cluster(rows: list[dict], free, objective=None, rel: float = SAME_OBJECTIVE,
            members: bool = False) -> list[dict]:
    """Distinct local optima among successful rows, best first, with basin counts.

    ``objective(params) -> ||dW||`` (optional) merges optima joined by a flat valley (equal
    objectives within ``rel``, the midpoint no higher). ``members``: each optimum also lists
    the keys of its rows (``"members"``, best first)."""
    lo = np.array([f.lower for f in free], float)
    width = np.array([f.upper - f.lower for f in free], float)
    width[width <= 0] = 1.0
    names = [f.name for f in free]
    ok = sorted((r for r in rows if r.get("success")),
                key=lambda r: r.get("objective_sense", 1) * r["objective"])  # best first, min or max
    optima: list[dict] = []
    for r in ok:
        u = (np.array([r["params"][n] for n in names]) - lo) / width
        for o in optima:
            if np.max(np.abs(u - o["_u"])) < SAME_OPTIMUM:
                o["_keys"].append(r.get("key"))
                break
        else:
            optima.append({"objective": r["objective"], "params": dict(r["params"]), "count": 0, "_u": u,
                           "objective_sense": r.get("objective_sense", 1), "_keys": [r.get("key")]})
    if objective is not None:
        merged: list[dict] = []
        for o in optima:
            for m in merged:
                if flat_between(m, o, objective, rel):
                    m["_keys"] += o["_keys"]
                    break
            else:
                merged.append(o)
        optima = merged
    for o in optima:
        o.pop("_u")
        keys = o.pop("_keys")
        o["count"] = len(keys)  # (its basin: the rows it holds)
        if members:
            o["members"] = keys
    return optima


def flat_between(a: dict, b: dict, objective, rel: float = SAME_OBJECTIVE) -> bool:
    """Objectives equal within ``rel`` (relative) and a midpoint no higher (to ``rel``): the
    same optimum along a flat valley."""
    fa, fb = a["objective"], b["objective"]
    if abs(fa - fb) > rel * max(abs(fa), abs(fb)):
        return False
    mid = {k: 0.5 * (a["params"][k] + b["params"][k]) for k in a["params"]}
    try:
        fm = objective(mid)
    except DamperCasadiError:
        return False
    sense = a.get("objective_sense", 1)  # a term to maximise: the midpoint no lower
    return sense * fm <= max(sense * fa, sense * fb) + rel * max(abs(fa), abs(fb))


@dataclass
class MultiStartResult:
    """Local optima with basin counts, the best, and the solve from the problem's own start."""

    problem: str
    seed: int
    free: tuple = field(default=(), repr=False)       # the FreeParameters (bounds)
    initial_reaches_best: bool = False
    starts: list = field(default_factory=list)        # one row per start
    optima: list = field(default_factory=list)
    from_initial: dict = field(default_factory=dict)

    @property
    def best(self) -> dict | None:
        """The best optimum found: the starts' best, or the solve from the problem's own start
        where that ends lower (a term to maximise: higher). That solve is no Sobol start, so the
        basin counts (``optima``) leave it out; a screened multi-start solves it in full too, and
        it can find a basin the screen's window does not separate."""
        b = self.optima[0] if self.optima else None
        fi = self.from_initial
        if fi.get("success") and fi.get("params"):
            sense = fi.get("objective_sense", 1)
            if b is None or sense * fi["objective"] < sense * b["objective"]:
                count = b["count"] if b is not None and _same(fi, b, self.free) else 0
                return {"objective": fi["objective"], "params": dict(fi["params"]), "count": count,
                        "objective_sense": sense, "from_initial": True}
        return b

    @property
    def failed(self) -> int:
        return sum(1 for r in self.starts if not r.get("success"))

    def to_dict(self) -> dict:
        b = self.best
        return {
            "problem": self.problem, "seed": self.seed, "n_starts": len(self.starts), "failed": self.failed,
            "failed_by_status": self.failures(),
            "best": {"objective": b["objective"], "params": b["params"]} if b else None,
            "optima": self.optima,
            "from_initial": {k: self.from_initial.get(k) for k in ("objective", "params", "status")},
            "from_initial_reaches_best": self.initial_reaches_best,
            "starts": [{**{k: r.get(k) for k in ("initial_params", "params", "objective", "status", "iterations",
                                                 "wall_s", "error")},
                        **({"screened_into": r["screened_into"]} if "screened_into" in r else {})}
                       for r in self.starts],
        }

    def failures(self) -> dict:
        """Ipopt status (or error) -> how many starts ended so; an optimum is only counted from
        a start that reached Solve_Succeeded (``Solved_To_Acceptable_Level`` is not a converged
        point)."""
        out: dict = {}
        for r in self.starts:
            if not r.get("success"):
                out[r.get("status", "unknown")] = out.get(r.get("status", "unknown"), 0) + 1
        return out

    def format_table(self) -> str:
        why = ", ".join(f"{v} {k}" for k, v in sorted(self.failures().items()))
        lines = [f"{self.problem}: {len(self.starts)} Sobol starts (seed {self.seed}), {len(self.optima)} distinct "
                 f"local optima, {self.failed} failed" + (f" ({why}; only Solve_Succeeded starts count as optima)"
                                                          if why else "")]
        for i, o in enumerate(self.optima, 1):
            params = ", ".join(f"{k}={v:.5g}" for k, v in o["params"].items())
            lines.append(f"  {i:>2}. ||dW|| = {o['objective']:.8g} N   reached by {o['count']:>3}   {params}")
        fi = self.from_initial
        if fi:
            params = ", ".join(f"{k}={v:.5g}" for k, v in (fi.get("params") or {}).items())
            same = ""
            if self.best and fi.get("success"):
                same = "  (the best optimum)" if self.initial_reaches_best else "  (NOT the best optimum)"
            lines.append(f"  from the problem's own start: ||dW|| = {fi.get('objective', float('nan')):.8g} N "
                         f"[{fi.get('status')}]  {params}{same}")
        return "\n".join(lines)


def _same(a: dict, b: dict, free, objective=None, rel: float = SAME_OBJECTIVE) -> bool:
    close = all(abs(a["params"][f.name] - b["params"][f.name]) / ((f.upper - f.lower) or 1.0) < SAME_OPTIMUM
                for f in free)
    return close or (objective is not None and flat_between(a, b, objective, rel))


def reaches_best(result: MultiStartResult, row: dict, objective=None) -> bool:
    """Whether a solve's optimum is the multi-start's best (the same parameters within
    :data:`SAME_OPTIMUM`, or joined to it by a flat valley of ``objective``)."""
    return bool(result.best and row.get("success") and _same(row, result.best, result.free, objective))


def multistart(recipe, n: int, seed: int = 0, backend: str | None = None, workers: int | None = None,
               dask_address: str | None = None, progress=None, screen: bool = False,
               journal=None, resume: bool = False) -> MultiStartResult:
    """Solve a problem from many starts; its distinct local optima.

    Solve a problem from ``n`` scrambled-Sobol starts inside its bounds and from its own start;
    distinct local optima with their basin counts.

    Parameters
    ----------
    recipe : ProblemRecipe or FitProblem
        A recipe (picklable: solved on ``backend``) or an already built problem (solved serially
        in this process).
    n, seed : int
        Number of starts and the Sobol sequence's seed.
    backend : {"processes", "serial", "dask"}, optional
        Default "processes" for a recipe; a FitProblem is always solved serially.
    workers, dask_address
        Processes to use, or the Dask scheduler's address.
    progress : callable, optional
        Called with one line per finished start.
    screen : bool
        Screen the starts first (from :data:`SCREEN_FROM` starts, on a lap of at least
        :data:`SCREEN_MIN_LAP_S`): each is solved on the lap's first :data:`SCREEN_FRACTION`
        (an eighth of the work per iteration), the optima found there are clustered as the
        full solves are, and one start per window optimum (its best) is solved on the whole lap
        from its window optimum; a merged start's row is that solve's (``screened_into`` names
        it), so basin counts include it. It can lose a basin where two starts that the whole lap
        would send to different optima meet in one optimum of the window (the window's
        landscape is not the lap's); a start whose window solve fails is solved in full, not
        dropped.
    journal : Path, optional
        A JSON-lines file each finished start is appended to at once (a recipe's solves), keyed
        on the starts' definition (:func:`start_definition`): what an interrupted multi-start
        keeps.
    resume : bool
        Take the journal's rows of the same definition instead of solving them again.

    Returns
    -------
    MultiStartResult
    """
    from damper_casadi.fit.problem import FitProblem, passed_step_checks
    from damper_casadi.studies.batch import shared_pool

    if isinstance(recipe, FitProblem):
        if backend not in (None, "serial"):
            raise DamperCasadiError(f"backend = {backend!r}: a built FitProblem is solved serially in this "
                                  "process; give a ProblemRecipe to solve on processes or Dask")
        return multistart_problem(recipe, n, seed, progress)
    backend = backend or "processes"
    recipe = recipe.frozen()  # the workers build from the spec read here, not from the file
    prob = recipe.build()
    free = prob.free
    starts = sobol_starts(free, n, seed)
    if backend != "serial":
        # the compiled libraries are built here once, into the build cache the workers load from
        # (otherwise every worker compiles the same library on a cold cache), and the step is
        # checked here once: the workers take this process's verdict with the recipe
        prob.transcribe()
        recipe = dataclasses.replace(recipe, step_checks=passed_step_checks())
    keys = [f"start_{i:03d}" for i in range(len(starts))]
    done, digest = _journalled(journal, resume, recipe, n, seed, screen, ["initial"] + keys, progress)
    with shared_pool():  # one pool of workers (processes) for the screen and the whole-lap solves after it
        return _screened_and_solved(recipe, prob, seed, keys, starts, backend, workers, dask_address, progress,
                                    screen, journal, done, digest)


def _screened_and_solved(recipe, prob, seed, keys, starts, backend, workers, dask_address, progress, screen,
                         journal, done, digest) -> MultiStartResult:
    """:func:`multistart` from its starts and its journal's rows: the screen (if asked), then
    the whole-lap solves."""
    from damper_casadi.studies.batch import Task, run_tasks

    into: dict = {}  # a screened-out start -> the start solved for it
    begin = dict(zip(keys, starts))
    initial = Task("initial", recipe)

    def kept(row):
        if journal is not None:
            from damper_casadi.studies import journal as jr

            jr.append(journal, {**row, "definition": digest})

    if screen and len(starts) >= SCREEN_FROM and prob.lap.duration >= SCREEN_MIN_LAP_S:
        # the problem's own start is solved in full whatever the screen finds: beside the screen
        first = None if "initial" in done else initial

        def on_initial(row):
            kept(row)
            if progress is not None:
                progress(f"[initial] the problem's own start on the whole lap: {row['status']}, "
                         f"{row_objective(row, 8)}")

        begin, into, own = _screen(recipe, prob, keys, starts, backend, workers, dask_address, progress,
                                   first, on_initial)
        done.update(own)
    elif screen and progress is not None:
        progress(f"screen skipped: it needs at least {SCREEN_FROM} starts and a lap of at least "
                 f"{SCREEN_MIN_LAP_S:g} s ({len(starts)} starts, a {prob.lap.duration:g} s lap); every start is "
                 f"solved in full")
    tasks = [initial] + [Task(k, recipe.with_starts(begin[k])) for k in keys if k not in into]
    solving = {t.key for t in tasks}
    done = {k: r for k, r in done.items() if k in solving}
    todo = [t for t in tasks if t.key not in done]
    count = [len(tasks) - len(todo)]

    def on_row(row):
        count[0] += 1
        kept(row)
        if progress is not None:
            progress(f"[{count[0]}/{len(tasks)}] {row['key']}: {row['status']}, {row_objective(row, 8)}")

    done.update({r["key"]: r for r in run_tasks(todo, backend=backend, workers=workers,
                                                 dask_address=dask_address, on_row=on_row)})
    rows = [done["initial"]]
    for k, s in zip(keys, starts):
        if k in into:
            rep = done[into[k]]
            rows.append({**rep, "key": k, "initial_params": dict(s), "screened_into": into[k], "wall_s": 0.0})
        else:
            rows.append({**done[k], "initial_params": dict(s)})
    return _result(prob, seed, rows)


def start_definition(recipe, n: int, seed: int, screen: bool) -> str:
    """The digest a multi-start's journal rows are keyed on: the fit's spec (with the digest of
    every file it reads), the recipe, the number of starts, the seed, the screen and the package
    version."""
    import hashlib

    from damper_casadi._version import __version__

    h = hashlib.sha256()
    h.update(recipe.frozen().spec().digest().encode())  # the fit whole, with its input files' digests
    h.update(repr((recipe, n, seed, bool(screen), __version__)).encode())
    return h.hexdigest()[:16]


def _journalled(journal, resume, recipe, n, seed, screen, keys, progress) -> tuple[dict, str]:
    """The rows of the solves ``keys`` a journal already holds (``resume``) and the definition's digest."""
    if journal is None:
        return {}, ""
    from pathlib import Path

    from damper_casadi.studies import journal as jr

    journal = Path(journal)
    digest = start_definition(recipe, n, seed, screen)
    if journal.exists() and not resume:
        journal.unlink()  # a new multi-start: the journal of the last one goes (its result file stays)
    jr.repair(journal)
    wanted = set(keys)
    have = {k: r for k, r in jr.read_rows(journal).items() if r.get("definition") == digest and k in wanted}
    if resume and progress is not None:
        progress(f"resume: {len(have)} of {len(keys)} starts from {journal}")
    return {k: {kk: v for kk, v in r.items() if kk != "definition"} for k, r in have.items()}, digest


def _screen(recipe, prob, keys, starts, backend, workers, dask_address, progress, initial=None,
            on_initial=None):
    """The screen of :func:`multistart`: ``(where each start's full solve begins, which starts
    are merged into which, {"initial": its row})``. ``initial`` (a task, optional): the
    problem's own start, solved on the whole lap in the same batch as the window's solves
    (submitted first: one worker solves it while the others screen), ``on_initial`` called
    with its row."""
    from damper_casadi.studies.batch import Task, run_tasks

    window = SCREEN_FRACTION * prob.lap.duration
    # the window takes the whole lap's path (compiled sweeps, converged implicit steps), though
    # shorter than the laps that are compiled by default
    short = dataclasses.replace(recipe, duration=window if recipe.duration is None else
                                min(window, float(recipe.duration)),
                                compiled=recipe.compiled if recipe.compiled is not None else
                                prob.compile_mode() is not False,
                                report=False)  # the window's optimum only: the whole-lap solve is checked
    tasks = [Task(k, short.with_starts(s)) for k, s in zip(keys, starts)]
    count = [0]

    def on_row(row):
        if row["key"] == "initial":
            if on_initial is not None:
                on_initial(row)
            return
        count[0] += 1
        if progress is not None:
            progress(f"[screen {count[0]}/{len(tasks)}] {row['key']}: {row['status']}, {row_objective(row, 8)} on "
                     f"the lap's first {window:.3g} s")

    from damper_casadi.interrupt import Interrupted

    sprob = short.build()
    # the window's simulation (its functions, about a second to build) is made here while the
    # workers screen, not after them: the clustering below simulates the window at midpoints
    warm = _beside(lambda: sprob.objective()) if backend != "serial" else None
    try:
        rows = run_tasks(([initial] if initial is not None else []) + tasks, backend=backend, workers=workers,
                         dask_address=dask_address, on_row=on_row)
    except Interrupted:
        raise Interrupted(f"interrupted during the screen after {count[0]} of {len(tasks)} window solves (a screen's "
                          f"window solves are not kept): the workers were stopped") from None
    if warm is not None:
        warm.join()
    own = {r["key"]: r for r in rows if r["key"] == "initial"}
    rows = [r for r in rows if r["key"] != "initial"]
    by_key = {r["key"]: r for r in rows}
    optima = cluster(rows, sprob.free, sprob.objective, SCREEN_SAME_OBJECTIVE, members=True)
    begin, into = {}, {}
    for o in optima:  # the best-objective start of each window optimum is solved on for it (its
        # first member: an optimum's parameters are its best row's), the others merged into it
        rep = by_key[o["members"][0]]
        begin[rep["key"]] = dict(rep["params"])
        into.update({k: rep["key"] for k in o["members"][1:]})
    for k, s in zip(keys, starts):
        if k not in begin and k not in into:
            begin[k] = s  # the window's solve failed: solved in full
    if progress is not None:
        progress(f"screen: {len(starts)} starts on the lap's first {window:.3g} s, {len(optima)} distinct optima "
                 f"there; {len(begin)} solved on the whole lap, {len(into)} merged into a start of their window "
                 f"optimum")
    return begin, into, own


def _beside(work):
    """``work()`` on a daemon thread, started now (its errors dropped: what it prepares is made
    again, raising, where it is used)."""
    import threading

    def run():
        try:
            work()
        except Exception:  # noqa: BLE001 -- the caller's own use reports it
            pass

    t = threading.Thread(target=run, daemon=True, name="damper_casadi-warm")
    t.start()
    return t


def _result(prob, seed, rows) -> MultiStartResult:
    prob = prob.checked()  # the optima are compared on the step they were solved at

    def objective(params):
        return prob.objective(params)

    res = MultiStartResult(prob.name, seed, free=tuple(prob.free), starts=rows[1:],
                           optima=cluster(rows[1:], prob.free, objective), from_initial=rows[0])
    res.initial_reaches_best = reaches_best(res, rows[0], objective)
    return res


def multistart_problem(problem, n: int, seed: int = 0, progress=None) -> MultiStartResult:
    """:func:`multistart` of an already built FitProblem, serially in this process."""
    import dataclasses

    from damper_casadi.fit.problem import FreeParameter
    from damper_casadi.studies.batch import _row_of

    problem = problem.checked()  # once: every start below is a copy on the chosen step
    starts = sobol_starts(problem.free, n, seed)
    rows = []
    for i, s in enumerate([None] + starts):
        p = problem if s is None else dataclasses.replace(
            problem, free=tuple(FreeParameter(f.name, f.lower, f.upper, s[f.name]) for f in problem.free))
        row = _row_of("initial" if s is None else f"start_{i - 1:03d}", p)
        rows.append(row)
        if progress is not None:
            progress(f"[{i + 1}/{n + 1}] {row['key']}: {row['status']}, {row_objective(row, 8)}")
    return _result(problem, seed, rows)


@dataclass(frozen=True)
class MultiStartTask:
    """A task solved from ``starts`` Sobol points (in one worker); its row holds the best optimum."""

    key: str
    recipe: ProblemRecipe
    echo: tuple = ()
    starts: int = 8
    seed: int = 0


def solve_multistart_task(task: MultiStartTask) -> dict:
    def work():
        ms = multistart_problem(task.recipe.build(), task.starts, task.seed)
        best = ms.best
        return {"success": best is not None, "status": "Solve_Succeeded" if best else "all_starts_failed",
                "objective": best["objective"] if best else float("nan"),
                "params": dict(best["params"]) if best else {}, "initial_params": {},
                "iterations": sum(int(r.get("iterations", 0)) for r in ms.starts), "optima": len(ms.optima),
                "error": ""}

    return _timed_row(task.key, dict(task.echo), work)
