"""One setup for several events: a fit over scenarios, each its own lap, road and objective.

A problem file with ``[[scenario]]`` tables shares the car, the free parameters, the constraints
and the solver, and gives each scenario its own ``lap``, ``road`` and ``objective`` (a scenario
that leaves one out takes the file's top-level table) and a ``weight``::

    [problem]
    name = "full7_events_knee4"
    model = "full_car_7dof"
    aggregate = "weighted"          # or "worst"

    [[scenario]]
    name = "grip"
    weight = 1.0
    lap = { source = "default" }
    objective = { kind = "grip" }

Each scenario enters by its relative regret ``r_i = s (v_i - v_i*)/|v_i*|``: its reported
value ``v_i`` against its own optimum ``v_i*`` (``s`` = +1 to minimise, -1 to maximise), zero at
that optimum and positive where the shared setup costs it, whatever its unit. So every
scenario is first solved alone (from the same start), which the regret table reports too; then
``aggregate = "weighted"`` minimises ``sum w_i r_i / sum w_i``, and ``"worst"`` the worst
scenario's, ``max_i r_i``, through an epigraph variable ``t`` (minimise ``t`` subject to
``r_i <= t``), so that the NLP stays smooth. The aggregate does not depend on the start (a
start-relative one would: its optimum moves with the start's values). One Ipopt solve over the
shared parameters (and each scenario's shooting states), every scenario's lap its own compiled
sweep with its exact gradient.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError, ParameterError

AGGREGATES = ("weighted", "worst")
SCENARIO_KEYS = ("name", "weight", "lap", "road", "objective")


@dataclass(frozen=True)
class ScenarioSpec:
    """A multi-scenario fit, described whole.

    Parameters
    ----------
    path : Path
    name, description : str
    aggregate : {"weighted", "worst"}
    scenarios : tuple of (str, float, FitSpec)
        Each scenario's name, weight and complete fit spec (the shared car, free parameters and
        solver with its own lap, road and objective).
    """

    path: Path
    name: str
    description: str
    aggregate: str
    scenarios: tuple

    @property
    def first(self):
        return self.scenarios[0][2]

    # what the listings and studies read of a spec
    model = property(lambda self: self.first.model)
    params = property(lambda self: self.first.params)
    options = property(lambda self: self.first.options)
    free = property(lambda self: self.first.free)
    fixed = property(lambda self: self.first.fixed)
    overrides = property(lambda self: self.first.overrides)

    def map_specs(self, fn) -> "ScenarioSpec":
        """The spec with ``fn`` applied to every scenario's FitSpec (``--set``, ``--dt``)."""
        return dataclasses.replace(self, scenarios=tuple((n, w, fn(s)) for n, w, s in self.scenarios))

    def to_dict(self) -> dict:
        return {"format": 1, "kind": "scenarios", "path": str(self.path), "name": self.name,
                "description": self.description, "aggregate": self.aggregate,
                "scenarios": [{"name": n, "weight": w, "spec": s.to_dict()} for n, w, s in self.scenarios]}

    @classmethod
    def from_dict(cls, d: dict, where: str = "scenario spec") -> "ScenarioSpec":
        from damper_casadi.fit.spec import FitSpec

        if not isinstance(d, dict) or d.get("kind") != "scenarios":
            raise ParameterError(f"{where}: not a multi-scenario spec")
        return cls(Path(d["path"]), d["name"], d.get("description", ""), d["aggregate"],
                   tuple((s["name"], float(s["weight"]), FitSpec.from_dict(s["spec"], f"{where}: {s['name']}"))
                         for s in d["scenarios"]))

    def digest(self) -> str:
        import hashlib
        import json

        return hashlib.sha256(json.dumps([self.aggregate, *[(n, w, s.digest()) for n, w, s in self.scenarios]],
                                         sort_keys=True).encode()).hexdigest()


def scenario_spec(path: Path, data: dict, spec_of_tables) -> ScenarioSpec:
    """The :class:`ScenarioSpec` of a problem file with ``[[scenario]]`` tables
    (``spec_of_tables(path, data)``: the problem-file reader of one fit's tables).

    Raises
    ------
    ParameterError
        Naming the file, scenario and key: an unknown key, a missing or repeated name, a weight
        that is not a positive number, an aggregate that is not one of :data:`AGGREGATES`.
    """
    from damper_casadi.textfile import check_keys

    where = f"problem file '{path}'"
    pr = dict(data.get("problem") or {})
    aggregate = pr.pop("aggregate", "weighted")
    if aggregate not in AGGREGATES:
        raise ParameterError(f"{where}: [problem] aggregate = {aggregate!r}; allowed: {', '.join(AGGREGATES)}")
    tables = data["scenario"]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ParameterError(f"{where}: [[scenario]] must be tables, one per scenario")
    out, seen = [], set()
    for i, sc in enumerate(tables, 1):
        w = f"{where}: [[scenario]] {i}"
        check_keys(sc, SCENARIO_KEYS, w, ParameterError)
        name = sc.get("name")
        if not isinstance(name, str) or not name.isidentifier() or name in seen:
            raise ParameterError(f"{w}: name = {name!r}; each scenario needs its own name, an identifier")
        seen.add(name)
        weight = sc.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not (weight > 0 and math.isfinite(weight)):
            raise ParameterError(f"{w} ({name}): weight = {weight!r}; a positive number")
        own = {k: v for k, v in data.items() if k != "scenario"}
        own["problem"] = {**pr, "name": f"{pr.get('name', path.stem)}_{name}"}
        for key in ("lap", "road", "objective"):
            if key in sc:
                own[key] = copy.deepcopy(sc[key])
        out.append((name, float(weight), spec_of_tables(path, own)))
    return ScenarioSpec(path, str(pr.get("name", path.stem)), str(pr.get("description", "")), aggregate, tuple(out))


def build_scenarios(spec: ScenarioSpec, build_problem, quick: bool = False, warm: dict | None = None,
                    compiled: bool | None = None) -> "ScenarioProblem":
    """The :class:`ScenarioProblem` of a spec (nothing simulated; ``build_problem`` builds each
    scenario's FitProblem from its FitSpec)."""
    probs = tuple((n, w, build_problem(s, quick=quick, warm=warm, compiled=compiled)) for n, w, s in spec.scenarios)
    return ScenarioProblem(spec.name, probs, spec.aggregate, probs[0][2].free, spec)


@dataclass(frozen=True)
class ScenarioProblem:
    """A fit over several scenarios sharing the free parameters.

    Parameters
    ----------
    name : str
    scenarios : tuple of (str, float, FitProblem)
    aggregate : {"weighted", "worst"}
    free : tuple of FreeParameter
        The shared free parameters (their starts and bounds are every scenario's).
    spec : ScenarioSpec, optional
    """

    name: str
    scenarios: tuple
    aggregate: str = "weighted"
    free: tuple = ()
    spec: ScenarioSpec | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.aggregate not in AGGREGATES:
            raise ParameterError(f"scenarios '{self.name}': aggregate = {self.aggregate!r}; allowed: "
                                 f"{', '.join(AGGREGATES)}")
        names = {tuple(f.name for f in p.free) for _, _, p in self.scenarios}
        if len(names) != 1:
            raise ParameterError(f"scenarios '{self.name}': every scenario must free the same parameters")

    def problems(self) -> list:
        """Each scenario's FitProblem with the shared free parameters, on its checked step."""
        return [dataclasses.replace(p, free=self.free).checked() for _, _, p in self.scenarios]

    def start_value(self, f) -> float:
        return self.scenarios[0][2].start_value(f)

    def solve(self, progress=None) -> "ScenarioResult":
        """Solve each scenario alone (its own optimum ``v*``), then the joint fit over the
        scenarios' relative regrets ``s (v - v*)/|v*|``: weighted, or the worst of them.

        Parameters
        ----------
        progress : callable, optional
            Called with a line of text per stage and Ipopt iteration.

        Returns
        -------
        ScenarioResult
            Failed (``success`` False) where a scenario alone does not converge: its optimum is
            the aggregate's reference."""
        from damper_casadi.fit.scenario_nlp import solve_joint

        t0 = time.perf_counter()
        probs = self.problems()
        rows, own = [], []
        for (name, weight, _), p in zip(self.scenarios, probs):
            bo = p.bound_objective()
            if progress is not None:
                progress(f"scenario {name} alone (its own optimum: the aggregate's reference and the regret table)")
            res = p.solve()
            own.append(res)
            rows.append({"name": name, "weight": weight, "lap": p.lap.name, "label": _label(bo), "unit": _unit(bo),
                         "sense": bo.sense, "start": float(res.initial_objective), "own": float(res.objective),
                         "own_status": res.status, "own_params": dict(res.params)})
        failed = [r["name"] for r, o in zip(rows, own) if not o.success]
        if failed:
            return ScenarioResult(self.name, self.aggregate, False, f"Scenario_Failed: {', '.join(failed)}", 0,
                                  time.perf_counter() - t0, {}, self._starts(), rows, None, self._spec_dict())
        if progress is not None:
            progress(f"the joint fit ({self.aggregate} aggregate of the relative regrets)")
        joint = solve_joint(self, probs, [o.objective for o in own], progress)
        for row, p in zip(rows, probs):
            row["joint"] = float(p.objective_value(joint["params"]))
            row["regret_pct"] = 100.0 * row["sense"] * (row["joint"] - row["own"]) / max(abs(row["own"]), 1e-300)
        return ScenarioResult(self.name, self.aggregate, joint["success"], joint["status"], joint["iterations"],
                              time.perf_counter() - t0, joint["params"], self._starts(), rows, joint.get("polish"),
                              self._spec_dict())

    def _starts(self) -> dict:
        return {f.name: self.start_value(f) for f in self.free}

    def _spec_dict(self) -> dict:
        return self.spec.to_dict() if self.spec is not None else {}


def _label(bo) -> str:
    return bo.terms[0].label if len(bo.terms) == 1 else "weighted objective"


def _unit(bo) -> str:
    return bo.terms[0].unit if len(bo.terms) == 1 else "1"


@dataclass(frozen=True)
class ScenarioResult:
    """The joint optimum of a multi-scenario fit and its regret table.

    Parameters
    ----------
    name, aggregate, status : str
    success : bool
    iterations : int
    wall_s : float
    params, initial_params : dict
        The shared free parameters [SI] at the optimum and the start.
    scenarios : list of dict
        Per scenario: ``name``, ``weight``, ``label``, ``unit``, ``sense``, ``start``, ``joint``
        (its value at the joint optimum), ``own`` (at its own optimum), ``regret_pct`` (how much
        worse the joint optimum is for it, positive).
    polish : dict or None
    spec : dict
    """

    name: str
    aggregate: str
    success: bool
    status: str
    iterations: int
    wall_s: float
    params: dict
    initial_params: dict
    scenarios: list
    polish: dict | None = None
    spec: dict = field(default_factory=dict, repr=False)

    @property
    def objective(self) -> float:
        """The aggregate at the optimum: the weighted mean or the worst of the scenarios'
        relative regrets ``s (v - v*)/|v*|`` (zero at a scenario's own optimum; nan without a
        joint optimum)."""
        if not all("joint" in row for row in self.scenarios):
            return float("nan")
        r = [row["regret_pct"] / 100.0 for row in self.scenarios]
        if self.aggregate == "worst":
            return float(max(r))
        w = [row["weight"] for row in self.scenarios]
        return float(np.dot(w, r) / sum(w))

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "objective": self.objective, "kind": "scenarios"}

    def format_table(self) -> str:
        """The regret table: each scenario's value at the start, the joint optimum and its own."""
        head = ["scenario", "weight", "objective", "start", "joint optimum", "own optimum", "regret"]
        rows = [[r["name"], f"{r['weight']:g}", f"{r['label']} [{r['unit']}] ({'max' if r['sense'] < 0 else 'min'})",
                 f"{r['start']:.6g}", f"{r['joint']:.6g}" if "joint" in r else "--", f"{r['own']:.6g}",
                 f"{r['regret_pct']:.3f} %" if "regret_pct" in r else "--"] for r in self.scenarios]
        from damper_casadi.texttable import aligned

        lines = aligned(head, rows)
        lines.append(f"{self.name}: {self.aggregate} aggregate, {self.status} in {self.iterations} iterations "
                     f"({self.wall_s:.1f} s); " + ", ".join(f"{k} = {v:.6g}" for k, v in self.params.items()) + " [SI]")
        return "\n".join(lines)


def refuse_study(spec, what: str) -> None:
    """A study that takes one fit refuses a multi-scenario problem, in one line."""
    if isinstance(spec, ScenarioSpec):
        raise DamperCasadiError(f"problem '{spec.name}' has {len(spec.scenarios)} scenarios: {what} takes a problem "
                                f"of one lap; solve it with 'damper-casadi solve {spec.name}'")
