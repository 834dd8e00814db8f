"""Pareto fronts between two objective terms, by epsilon constraints.

Given a problem (its model, free parameters, lap and road) and two terms A and B:

1. the two ends: A alone and B alone;
2. ``points - 2`` interior points: A optimised with B held at ``epsilon`` (``B <= eps`` for
   a term to minimise, ``B >= eps`` for one to maximise), the epsilons evenly spaced
   between B at A's optimum and B's own optimum.

Epsilon constraints rather than weighted sums: a weighted sum only reaches the convex
hull of the front, so a front with a dent has points no weighting finds; an epsilon
constraint reaches every point, and it gives points evenly spaced in B, where weights
crowd them. Each interior point is warm-started from its neighbour: the points are solved
in two chains, one from each end towards the middle, a chain's next point starting from
its last optimum; the two chains run side by side on the sweep backends (two workers), or
one after the other with ``serial``.

Each finished point is appended to ``rows.jsonl`` in the output folder, with a key that
hashes the whole definition (problem file contents, terms, points, lap options, package
version); ``resume`` re-solves only what is missing, failed or stale. Points that failed
or that another point dominates are marked in the table, never dropped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

from damper_casadi.errors import DamperCasadiError

#: passes that re-solve dominated points from the points that dominate them
MAX_RETRY_ROUNDS = 3
#: two points whose terms agree within this relative tolerance are equal in that term (dominance)
DOMINANCE_RTOL = 1e-6


def _term_desc(kind: str, problem: str | None = None) -> tuple:
    """A term of ``kind`` as a recipe's sorted ``(key, value)`` tuple: the problem's own term of
    that kind with its options (its ``.tir`` tyres as absolute paths; its weight dropped, the
    front weighs nothing), or the kind's defaults where the problem has none."""
    from damper_casadi.fit.objectives.grip import tyre_path

    for t in _problem_terms(problem) if problem is not None else ():
        if t.kind != kind:
            continue
        items = {"kind": kind}
        for f in dataclasses.fields(t):
            if not f.init or f.name in ("weight", "relative_to"):
                continue
            v = getattr(t, f.name)
            if f.default is not dataclasses.MISSING and v == f.default:
                continue
            if isinstance(v, str) and v.lower().endswith(".tir"):
                v = str(tyre_path(v, t.relative_to))
            items[f.name] = v
        return tuple(sorted(items.items()))
    return (("kind", kind),)


def _problem_terms(problem: str) -> tuple:
    """The terms of a problem's own objective (its [objective] table), read afresh: a cache
    would keep an edited problem's old terms in a long-lived process."""
    from damper_casadi.fit.problem_file import load_problem_spec

    obj = load_problem_spec(problem).objective
    return tuple(getattr(obj, "terms", None) or ())


@dataclass(frozen=True)
class ParetoSpec:
    """A trade-off front between two objective terms of one problem.

    Parameters
    ----------
    problem : str
        A bundled problem name or a problem file.
    objectives : tuple of two str
        Two term kinds (``("grip", "comfort")``).
    points : int
        Points on the front, the two ends included (3 to 200).
    quick : bool
        The problem's short lap.
    lap_file : str, optional
        A lap CSV replacing the problem's lap.
    """

    problem: str
    objectives: tuple  # two term kinds
    points: int = 7
    quick: bool = False
    lap_file: str | None = None
    overrides: tuple = ()  # (name, SI value) of --set

    def __post_init__(self) -> None:
        from damper_casadi.fit.objectives import TERM_KINDS

        if len(self.objectives) != 2:
            raise DamperCasadiError(f"--objectives: give two terms, e.g. grip,comfort (got {len(self.objectives)}: "
                                    f"{','.join(self.objectives)})")
        if self.objectives[0] == self.objectives[1]:
            raise DamperCasadiError(f"--objectives: the two terms are the same ({self.objectives[0]})")
        for k in self.objectives:
            if k not in TERM_KINDS or k in ("sum_of_squares",):
                allowed = sorted(set(TERM_KINDS) - {"sum_of_squares"})
                raise DamperCasadiError(f"--objectives: unknown term '{k}'; allowed: {', '.join(allowed)}")
        if not (isinstance(self.points, int) and 3 <= self.points <= 200):
            raise DamperCasadiError(f"--points {self.points}: give 3 to 200 points (the two ends and the middle)")

    def definition_hash(self) -> str:
        """The hash a front's journal is keyed on.

        The hash a front's journal is keyed on: the definition and the contents of every
        file the problem reads (so a resumed front re-solves what changed)."""
        from damper_casadi._version import __version__
        from damper_casadi.fit.problem_file import content_digest, input_files, load_problem_spec, problem_path

        text = problem_path(self.problem).read_text()
        # the contents of every file the problem reads (model, parameters and their base
        # chain, the lap, .tir tyres), not their paths
        files = content_digest(input_files(load_problem_spec(self.problem), self.lap_file))
        h = hashlib.sha256()
        for part in (text.encode(), files,
                     repr((self.objectives, self.points, self.quick, tuple(sorted(self.overrides)))).encode(),
                     __version__.encode()):
            h.update(part)
            h.update(b"\0")
        return h.hexdigest()[:16]


#: a lexicographic attempt (:meth:`_Front.lexicographic`) starts at the end's own optimum, where
#: its bound is all but active: it gains what a flat optimum leaves within a few dozen iterations
#: (7 on the quick grip/comfort front) or not at all (the comfort end's, optimising grip with
#: comfort held at its own minimum, spent 239 iterations and 96 s before Ipopt called the bound
#: infeasible), so it stops here, unpolished, and the end stays as it was
LEXICOGRAPHIC_MAX_ITER = 40


def _recipe(spec: ParetoSpec, optimise: str, bound: tuple | None, starts: dict | None, max_iter: int | None = None):
    from damper_casadi.studies.batch import ProblemRecipe

    rb: tuple = ()
    if bound is not None:
        rb = ((_term_desc(bound[0], spec.problem), bound[1], bound[2]),)
    # a start from a neighbour's optimum is already good: an interior-point method started with
    # the default barrier and bound push would first walk away from it (and, on these
    # multi-modal fronts, into another basin)
    warm = (("mu_strategy", "monotone"), ("mu_init", 1e-6), ("bound_push", 1e-6), ("bound_frac", 1e-6)) \
        if starts else ()
    r = ProblemRecipe(problem=spec.problem, lap_file=spec.lap_file, quick=spec.quick,
                      objective=(_term_desc(optimise, spec.problem),), term_bounds=rb, ipopt_options=warm,
                      overrides=tuple(spec.overrides), max_iter=max_iter,
                      polish=False if max_iter is not None else None)
    return r.with_starts(starts) if starts else r


def _solve_row(spec: ParetoSpec, key: str, optimise: str, bound, starts, max_iter: int | None = None) -> dict:
    """One point, solved in this process (a row, never raising for a bad point)."""
    from damper_casadi.studies.batch import Task, solve_task

    return solve_task(Task(key, _recipe(spec, optimise, bound, starts, max_iter)))


@dataclass(frozen=True)
class ParetoTask:
    """One point of the front for a worker (picklable)."""

    key: str
    spec: ParetoSpec
    optimise: str
    bound: tuple | None
    starts: dict | None
    echo: tuple = ()
    max_iter: int | None = None


def solve_point(task: ParetoTask) -> dict:
    """Worker entry: one point -> its row."""
    return _solve_row(task.spec, task.key, task.optimise, task.bound, task.starts, task.max_iter)


def _values(row: dict, spec: ParetoSpec, problem_terms) -> tuple[float, float]:
    a, b = spec.objectives
    t = row.get("terms") or {}
    la, lb = problem_terms
    return float(t.get(la, math.nan)), float(t.get(lb, math.nan))


def run_pareto(spec: ParetoSpec, out_dir, backend: str = "processes", workers: int | None = None,
               dask_address: str | None = None, resume: bool = False, progress=None) -> dict:
    """Compute the front by epsilon constraints; write ``pareto.csv``, ``pareto.json`` and ``pareto.png``.

    Parameters
    ----------
    spec : ParetoSpec
    out_dir : str or Path
        The output folder (with its ``rows.jsonl`` journal).
    backend : {"processes", "serial", "dask"}
    workers : int, optional
    dask_address : str, optional
    resume : bool
        Reuse the journal's rows of the same definition.
    progress : callable, optional

    Returns
    -------
    dict
        The summary written to ``pareto.json`` (each point's terms, parameters, and whether it
        is dominated or a duplicate of another)."""
    front = _Front(spec, Path(out_dir), backend, workers, dask_address, resume, progress)
    front.say(f"pareto front of {spec.problem}: {front.labels[0]} against {front.labels[1]}, {spec.points} points; "
              f"free {', '.join(front.free)}")
    front.solve_ends()
    front.settle_ends()
    front.make_ends_lexicographic()
    rows = front.solve_grid()
    mark_duplicates(rows, front.free)
    return _write(front.out, spec, rows, front.labels, front.units, front.sense, front.free)


class _Front:
    """The state of one front's computation: its terms, its journal (``have``: key -> the
    row kept) and the steps :func:`run_pareto` takes in turn."""

    def __init__(self, spec: ParetoSpec, out: Path, backend, workers, dask_address, resume: bool, progress):
        from damper_casadi.fit.objectives import term_from_dict
        from damper_casadi.fit.problem_file import build_problem, load_problem_spec
        from damper_casadi.studies import journal

        self.spec, self.out, self.backend, self.workers, self.dask_address = spec, out, backend, workers, dask_address
        self.say = progress or (lambda m: None)
        if out.exists() and not out.is_dir():
            raise DamperCasadiError(f"--out '{out}' exists and is not a directory")
        pspec = load_problem_spec(spec.problem)  # fails early on a bad problem
        self.a_kind, self.b_kind = spec.objectives
        # the problem's own terms of these kinds, with their options (a .tir tyre, a comfort point)
        ta, tb = (term_from_dict(dict(_term_desc(k, spec.problem))) for k in (self.a_kind, self.b_kind))
        # build once here: a term that cannot be measured on this problem fails before any solve
        base = build_problem(pspec, lap_file=spec.lap_file, quick=spec.quick)
        probe = dataclasses.replace(base, objective_terms=ta, objective_output=None, term_bounds=((tb, None, None),))
        self.labels = (ta.label, tb.label)
        self.units = (ta.unit, tb.unit)
        self.sense = (1 if ta.sense == "min" else -1, 1 if tb.sense == "min" else -1)
        self.free = [f.name for f in probe.free]
        out.mkdir(parents=True, exist_ok=True)
        self.jpath = out / "rows.jsonl"
        self.digest = spec.definition_hash()
        if self.jpath.exists() and not resume and journal.read_rows(self.jpath):
            raise DamperCasadiError(f"'{out}' already holds a Pareto front ({self.jpath.name}); use --resume or "
                                    "another --out")
        journal.repair(self.jpath)
        rows = journal.read_rows(self.jpath)
        self.have: dict = {k: r for k, r in rows.items() if r.get("definition") == self.digest} if resume else {}
        stale = len(rows) - len(self.have) if resume else 0
        if stale:
            self.say(f"{stale} journal row(s) belong to another definition (problem, terms, points or lap changed): "
                     f"re-solving those points")
        self.bound_of_job: dict = {}

    def values(self, row) -> tuple[float, float]:
        return _values(row, self.spec, self.labels)

    # --- the journal ---------------------------------------------------------------------

    def record(self, row) -> None:
        """Journal a solved point and keep it."""
        from damper_casadi.studies import journal

        row["definition"] = self.digest
        for flag in ("tried_from_other", "lexicographic_tried"):  # an end's phases stay done
            if self.have.get(row["key"], {}).get(flag):
                row.setdefault(flag, True)
        if row["key"] in self.bound_of_job and "bound" not in row:
            row["bound"] = self.bound_of_job[row["key"]]
        journal.append(self.jpath, row)
        self.have[row["key"]] = row
        va, vb = self.values(row)
        self.say(f"  {row['key']}: {row['status']}, {self.labels[0]} = {va:.6g} {self.units[0]}, {self.labels[1]} = "
                 f"{vb:.6g} {self.units[1]} ({row.get('wall_s', float('nan')):.1f} s)")

    def mark(self, key, **flags) -> None:
        """Journal that an attempt on ``key`` was made and kept nothing (so a resume does not
        make it again): the row again, with ``flags``."""
        from damper_casadi.studies import journal

        row = dict(self.have[key], **flags)
        journal.append(self.jpath, row)
        self.have[key] = row

    def ok(self, key, bound=None) -> bool:
        """A converged row for ``key`` (an interior point: solved under this ``bound``, not under
        an epsilon of an earlier grid)."""
        r = self.have.get(key) or {}
        return bool(r.get("success")) and (bound is None or r.get("bound") == list(bound))

    # --- solving -------------------------------------------------------------------------

    def run(self, jobs) -> None:
        """Solve [(key, optimise, bound, starts)] side by side on the backend."""
        jobs = [j for j in jobs if not self.ok(j[0], j[2] if j[0].startswith("eps_") else None)]
        if not jobs:
            return
        self.bound_of_job.update({j[0]: list(j[2]) for j in jobs})
        tasks = [ParetoTask(key, self.spec, opt, bound, starts) for key, opt, bound, starts in jobs]
        if self.backend == "serial" or len(tasks) == 1:
            for t in tasks:
                self.record(solve_point(t))
            return
        from damper_casadi.studies.batch import run_tasks

        run_tasks(tasks, backend=self.backend, workers=self.workers, dask_address=self.dask_address,
                  on_row=self.record, fn=solve_point)

    def solve_again(self, key, optimise_kind, bound, start, current, tol=0.0) -> bool:
        """Point ``key`` solved again from the parameters ``start``; the new row is kept when it
        beats ``current`` in the point's own term by more than ``tol``."""
        i = 0 if optimise_kind == self.a_kind else 1
        row = solve_point(ParetoTask(key, self.spec, optimise_kind, bound, start))
        if row.get("success") and self.sense[i] * self.values(row)[i] < self.sense[i] * current - tol:
            self.record(row)
            return True
        return False

    def solve_ends(self) -> None:
        """Each end: one term optimised alone (the other evaluated).

        Raises
        ------
        DamperCasadiError
            An end did not converge: there is no front without its ends."""
        a, b = self.a_kind, self.b_kind
        self.run([("end_a", a, (b, None, None), None), ("end_b", b, (a, None, None), None)])
        bad = [k for k in ("end_a", "end_b") if not (self.have.get(k) or {}).get("success")]
        if bad:
            raise DamperCasadiError(f"pareto: the end point(s) {', '.join(bad)} did not converge "
                                    f"({'; '.join(str((self.have.get(k) or {}).get('status')) for k in bad)}); "
                                    f"no front without its ends (see {self.jpath})")

    def settle_ends(self) -> None:
        """The ends are final before the epsilon grid is laid between them: each end is also
        solved from the other end's optimum (the problems are multi-modal: the grip end of the
        quick grip/comfort front is 0.27 % better from there), and again while the other end
        beats it in its own term (a local optimum)."""
        have, sense = self.have, self.sense
        for _round in range(MAX_RETRY_ROUNDS):
            improved = False
            for key, i, other in (("end_a", 0, "end_b"), ("end_b", 1, "end_a")):
                vm, vt = self.values(have[key])[i], self.values(have[other])[i]
                beaten = sense[i] * vt < sense[i] * vm - 1e-9 * max(abs(vm), 1e-300)
                if not beaten and (_round or have[key].get("tried_from_other")):
                    continue
                self.say(f"  {key} is beaten in its own term by {other}: solving it again from there" if beaten else
                         f"  {key} solved again from {other}'s optimum (another basin?)")
                improved |= self.solve_again(key, self.spec.objectives[i], (self.spec.objectives[1 - i], None, None),
                                             dict(have[other].get("params") or {}), vm)
                self.mark(key, tried_from_other=True)
            if not improved:
                break

    def lexicographic(self, key, i, start) -> bool:
        """End ``key`` (the optimum of term ``i``) made lexicographic: the other term optimised,
        from the parameters ``start``, among the designs within half the dominance tolerance of
        the end's own optimum; kept when the other term improves. A flat optimum (grip with a
        damper on its bound) leaves the other term free to improve at no cost, and an end that
        did not take it would be dominated by its own neighbour on the front."""
        sense, objectives = self.sense, self.spec.objectives
        v = self.values(self.have[key])
        tol = 0.5 * DOMINANCE_RTOL * max(abs(v[i]), 1e-300)
        lim = v[i] + sense[i] * tol
        bound = (objectives[i], None, lim) if sense[i] > 0 else (objectives[i], lim, None)
        row = solve_point(ParetoTask(key, self.spec, objectives[1 - i], bound, dict(start or {}),
                                     max_iter=LEXICOGRAPHIC_MAX_ITER))
        w = self.values(row) if row.get("success") else None
        # within the dominance tolerance of the end's own optimum (the bound holds to Ipopt's tolerance)
        if w is None or not (sense[1 - i] * w[1 - i] < sense[1 - i] * v[1 - i]
                             and sense[i] * w[i] <= sense[i] * v[i] + 1.9 * tol):
            return False
        row["lexicographic"] = True
        self.record(row)
        self.say(f"  {key}: {self.labels[1 - i]} improved to {w[1 - i]:.6g} at the same {self.labels[i]} (a flat "
                 f"optimum)")
        return True

    def make_ends_lexicographic(self) -> None:
        """Each end made lexicographic once (journalled, so a resumed front does not again)."""
        for key, i in (("end_a", 0), ("end_b", 1)):
            if not (self.have[key].get("lexicographic") or self.have[key].get("lexicographic_tried")):
                if not self.lexicographic(key, i, self.have[key].get("params")):
                    self.mark(key, lexicographic_tried=True)  # the end stays as it is

    def bound_of(self, e):
        """The epsilon constraint on the second term at ``e``."""
        return (self.b_kind, e, None) if self.sense[1] < 0 else (self.b_kind, None, e)

    def solve_grid(self) -> list[dict]:
        """The epsilon grid laid between the ends and solved; where solving the front moves an
        end (a point between beat it in its own term: the end was a local optimum), the grid is
        laid again between the final ends and its points solved again (at most
        :data:`MAX_RETRY_ROUNDS` times). Returns the front's rows, dominance marked."""
        for _relay in range(MAX_RETRY_ROUNDS):
            ends_at_grid = [self.values(self.have[k]) for k in ("end_a", "end_b")]
            b_at_a, b_best = ends_at_grid[0][1], ends_at_grid[1][1]
            n_in = self.spec.points - 2
            eps = [b_at_a + (b_best - b_at_a) * (k + 1) / (n_in + 1) for k in range(n_in)]
            self._solve_chains(eps)
            keys = ["end_a"] + [f"eps_{k:03d}" for k in range(n_in)] + ["end_b"]
            self._retry_dominated_points(keys, eps)
            if [self.values(self.have[k]) for k in ("end_a", "end_b")] == ends_at_grid:
                break
            self.say("  an end moved while the front was solved: the epsilon grid is laid again between the final "
                     "ends")
        rows = _rows(keys, self.have, eps, self.labels, self.free, self.spec)
        mark_dominated(rows, self.labels, self.sense)
        return rows

    def _solve_chains(self, eps) -> None:
        """The grid's points in two chains towards the middle, each warm-started from its neighbour."""
        n_in = len(eps)
        left = list(range(0, (n_in + 1) // 2))
        right = list(range(n_in - 1, (n_in + 1) // 2 - 1, -1))
        prev_l, prev_r = self.have["end_a"], self.have["end_b"]
        for step in range(max(len(left), len(right))):
            jobs = []
            if step < len(left):
                k = left[step]
                jobs.append((f"eps_{k:03d}", self.a_kind, self.bound_of(eps[k]), prev_l.get("params")))
            if step < len(right):
                k = right[step]
                jobs.append((f"eps_{k:03d}", self.a_kind, self.bound_of(eps[k]), prev_r.get("params")))
            self.run(jobs)
            if step < len(left):
                r = self.have.get(f"eps_{left[step]:03d}")
                prev_l = r if r and r.get("success") else prev_l
            if step < len(right):
                r = self.have.get(f"eps_{right[step]:03d}")
                prev_r = r if r and r.get("success") else prev_r

    def _retry_dominated_points(self, keys, eps) -> None:
        """A local optimum that another point dominates is re-solved from the parameters of
        each point that dominates it and of each of its neighbours on the front (the front's
        problems are multi-modal: a warm start from the other side escapes where the
        dominator's basin does not); the best is kept, up to :data:`MAX_RETRY_ROUNDS` passes."""
        bounds = {"end_a": (self.b_kind, None, None), "end_b": (self.a_kind, None, None),
                  **{f"eps_{k:03d}": self.bound_of(e) for k, e in enumerate(eps)}}
        optimise = {k: (self.b_kind if k == "end_b" else self.a_kind) for k in keys}
        for _round in range(MAX_RETRY_ROUNDS):
            rows = _rows(keys, self.have, eps, self.labels, self.free, self.spec)
            mark_dominated(rows, self.labels, self.sense)
            improved = False
            for j, r in enumerate(rows):
                if r["dominated"]:
                    improved |= _retry_dominated(j, rows, keys, self.free, self.labels, self.sense, self.have,
                                                 optimise, bounds, self.a_kind, self.say, self.solve_again,
                                                 self.lexicographic, self.mark)
            if not improved:
                break


def _retry_dominated(j, rows, keys, free, labels, sense, have, optimise, bounds, a_kind, say, solve_again,
                     lexicographic, mark) -> bool:
    """Point ``rows[j]`` (dominated) solved again from each point that dominates it (the best in
    the optimised term first) and from its neighbours on the front; True when a solve was kept.
    The starts tried are journalled (``retried_from_all``) so that a resumed front does not try
    them again."""
    r = rows[j]
    key = r["key"]
    better = sorted((q for q in rows if q["success"] and q is not r
                     and sense[0] * q[labels[0]] <= sense[0] * r[labels[0]]
                     and sense[1] * q[labels[1]] <= sense[1] * r[labels[1]]), key=lambda q: sense[0] * q[labels[0]])
    near = [rows[k] for k in (j - 1, j + 1) if 0 <= k < len(rows) and rows[k]["success"]]
    tried = [dict(x) for x in have[key].get("retried_from_all") or []]
    if have[key].get("retried_from"):
        tried.append(dict(have[key]["retried_from"]))
    i = 0 if optimise[key] == a_kind else 1
    kept_any = False
    for q in better + [q for q in near if q not in better]:
        start = {n: q[n] for n in free}
        if start in tried:  # a resumed front: tried before
            continue
        tried.append(start)
        how = "dominated by" if q in better else "dominated; its neighbour is"
        say(f"  {key} is {how} {q['key']}: solving it again from there")
        current = float((have[key].get("terms") or {}).get(labels[i], r[labels[i]]))
        kept = solve_again(key, optimise[key], bounds[key], start, current, 1e-12)
        if key in ("end_a", "end_b"):  # an end no better in its own term: in the other
            kept |= lexicographic(key, i, start)
        kept_any |= kept
    if tried:
        mark(key, retried_from_all=tried)
    return kept_any


def mark_duplicates(rows: list[dict], free, rtol: float = 1e-6) -> None:
    """Set ``duplicate_of`` on each converged row whose design (every free parameter, to
    ``rtol``) is an earlier converged row's: the same design is one point of the front, not
    two (an epsilon constraint inactive at a neighbour's optimum gives it again)."""
    seen: list = []
    for r in rows:
        r["duplicate_of"] = None
        if not r["success"]:
            continue
        for q in seen:
            if all(abs(r[n] - q[n]) <= rtol * max(abs(q[n]), abs(r[n]), 1e-300) for n in free):
                r["duplicate_of"] = q["point"]
                break
        else:
            seen.append(r)


def _rows(keys, have, eps, labels, free, spec) -> list[dict]:
    rows = []
    for i, key in enumerate(keys):
        r = have.get(key) or {"status": "missing", "success": False, "params": {}, "terms": {}}
        va, vb = _values(r, spec, labels)
        rows.append({"point": i, "key": key, "epsilon": None if key.startswith("end") else eps[i - 1],
                     labels[0]: va, labels[1]: vb, **{n: r.get("params", {}).get(n, math.nan) for n in free},
                     "status": r.get("status"), "success": bool(r.get("success")), "error": r.get("error", ""),
                     "wall_s": r.get("wall_s")})
    return rows


def mark_dominated(rows: list[dict], labels, sense, rtol: float = DOMINANCE_RTOL) -> None:
    """Set ``dominated`` on each row: a converged point another converged point beats in both
    terms (one strictly, beyond ``rtol``), or a failed one (``None``)."""
    good = [r for r in rows if r["success"]]
    for r in rows:
        if not r["success"]:
            r["dominated"] = None
            continue
        a, b = sense[0] * r[labels[0]], sense[1] * r[labels[1]]
        r["dominated"] = False
        for q in good:
            if q is r:
                continue
            qa, qb = sense[0] * q[labels[0]], sense[1] * q[labels[1]]
            ta, tb = rtol * max(abs(a), 1e-300), rtol * max(abs(b), 1e-300)
            if qa <= a + ta and qb <= b + tb and (qa < a - ta or qb < b - tb):
                r["dominated"] = True
                break


def _write(out: Path, spec, rows, labels, units, sense, free) -> dict:
    import csv
    import io

    from damper_casadi.inputs.lap import write_atomic

    head = ["point", "key", "epsilon", f"{labels[0]} [{units[0]}]", f"{labels[1]} [{units[1]}]",
            *free, "status", "dominated", "duplicate_of", "error"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head)
    for r in rows:
        w.writerow([r["point"], r["key"], r["epsilon"], r[labels[0]], r[labels[1]], *[r[n] for n in free],
                    r["status"], r["dominated"], r.get("duplicate_of"), r["error"]])
    write_atomic(out / "pareto.csv", buf.getvalue())
    converged = sum(1 for r in rows if r["success"])
    summary = {"problem": spec.problem, "objectives": list(spec.objectives), "labels": list(labels),
               "units": list(units), "senses": ["min" if s > 0 else "max" for s in sense],
               "points": len(rows), "converged": converged,
               "non_dominated": sum(1 for r in rows if r["success"] and not r["dominated"]
                                    and r.get("duplicate_of") is None),
               "distinct_designs": sum(1 for r in rows if r["success"] and r.get("duplicate_of") is None),
               "quick": spec.quick, "rows": rows, "files": ["pareto.csv", "pareto.json", "pareto.png"],
               "out": str(out)}
    write_atomic(out / "pareto.json", json.dumps(summary, indent=2, default=float))
    plot_front(rows, labels, units, free, out / "pareto.png", spec)
    from damper_casadi.studies.results import ParetoResult

    return ParetoResult(summary)


def plot_front(rows, labels, units, free, path, spec) -> None:
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    ok = [r for r in rows if r["success"] and not r["dominated"] and r.get("duplicate_of") is None]
    dom = [r for r in rows if r["success"] and r["dominated"]]
    x = [r[labels[1]] for r in ok]
    y = [r[labels[0]] for r in ok]
    a.plot(x, y, "o-", color="C0", label="front")
    if dom:
        a.plot([r[labels[1]] for r in dom], [r[labels[0]] for r in dom], "x", color="C3", ms=9, label="dominated")
    for r in ok:
        a.annotate(str(r["point"]), (r[labels[1]], r[labels[0]]), textcoords="offset points", xytext=(4, 4),
                   fontsize=7)
    failed = [r for r in rows if not r["success"]]
    title = f"{spec.problem}: {labels[0]} against {labels[1]}"
    if failed:
        title += f" ({len(failed)} point(s) failed: {', '.join(r['key'] for r in failed)})"
    a.set(xlabel=f"{labels[1]} [{units[1]}]", ylabel=f"{labels[0]} [{units[0]}]", title=title)
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
    for n in free:
        b.plot(x, [r[n] for r in ok], "o-", ms=4, label=n)
    b.set(xlabel=f"{labels[1]} [{units[1]}]", ylabel="parameter value [SI]", title="the parameters along the front")
    b.grid(alpha=0.3)
    b.legend(fontsize=8, ncol=2)
    save_figure(fig, path)
    plt.close(fig)  # written, not returned: free it
