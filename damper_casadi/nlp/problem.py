"""FitProblem: the optimal damper/inerter fit (what is asked, checked); its NLP is built by
:mod:`damper_casadi.nlp.transcription`, its objective terms live in
:mod:`damper_casadi.nlp.objectives`, its outcome in :mod:`damper_casadi.nlp.result`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.lap import Lap
from damper_casadi.inputs.roads import WheelRoads
from damper_casadi.nlp.result import LBF_S_PER_IN, FitResult, SolveError, display_value  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class FreeParameter:
    """A parameter the fit chooses.

    Parameters
    ----------
    name : str
        Model parameter name (``c1f``, ``bf``, ...).
    lower, upper : float
        Bounds [SI].
    initial : float, optional
        Starting value [SI]; the parameter set's value when None.
    """

    name: str
    lower: float = 0.0
    upper: float = math.inf
    initial: float | None = None



@dataclass(frozen=True)
class FitProblem:
    """A damper or inerter fit.

    Parameters
    ----------
    name : str
    model : damper_casadi.catalog.Model
        The model with its parameter set and build options.
    free : tuple of FreeParameter
    lap : Lap
        Drives the model; its time step is the RK4 step.
    roads : WheelRoads or None
    fixed : dict
        Parameter values [SI] replacing the set's (e.g. a previous stage's optimum).
    steps_per_interval : int
        RK4 steps per shooting interval.
    c2_le_c1 : bool
        Constrain each knee damper's high-speed slope below its low-speed slope.
    wheel_travel : float or None
        Bound on every spring's deflection from static [m] at every sample (FSAE: 1 in).
    inputs : dict
        Input name -> source (``"lap.ay"``, ``"road.lf"``, ``"0 m"``) for the inputs that do
        not follow the naming convention (:mod:`damper_casadi.inputs.inputmap`).
    objective_terms : Objective, Term, list of Term or str, optional
        What the fit minimises (:mod:`damper_casadi.nlp.objectives`): by default the
        thesis's ``||dW||``; an output's name minimises that output's sum of squares.
    objective_output : str, optional
        Shorthand for ``objective_terms=SumOfSquares(output=...)``.
    term_bounds : tuple of (Term, lower, upper)
        Terms held within bounds (in their units) as constraints: the epsilon constraints
        of a Pareto front.
    hessian : {"limited-memory", "exact"}
    transcription : {"multiple_shooting", "single_shooting"}
        Multiple shooting (interval start states are decision variables) or the reduced
        problem in the free parameters alone, one RK4 sweep with its exact adjoint gradient.
    compiled : bool or None
        Evaluate the RK4 step and its first derivatives as generated C, compiled once with
        the system compiler and kept in the build cache (:mod:`damper_casadi.codegen`):
        about 8 times faster per Ipopt iteration than CasADi's virtual machine. The first
        solve of a model pays the compilation (about 7 s for the 7DOF car), later ones load
        the cached library. ``None`` (the default) compiles when a C compiler is found and
        the lap has at least :attr:`COMPILE_FROM_STEPS` steps (see benchmarks/bench_fit.py).
    max_iter : int
    tol : float
        Ipopt's tolerance on the scaled NLP.
    """

    name: str
    model: object
    free: tuple
    lap: Lap
    roads: WheelRoads | None = None
    fixed: dict = field(default_factory=dict)
    steps_per_interval: int = 50
    c2_le_c1: bool = False
    wheel_travel: float | None = None
    hessian: str = "limited-memory"
    transcription: str = "multiple_shooting"
    compiled: bool | None = None
    max_iter: int = 200
    tol: float = 1e-8
    description: str = ""
    inputs: dict = field(default_factory=dict)
    objective_terms: object = None
    objective_output: str | None = None
    term_bounds: tuple = ()
    _cache: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        from damper_casadi.inputs.inputmap import resolve_sources
        from damper_casadi.nlp.objectives import Objective, SumOfSquares, Term

        resolve_sources(self.model.topology.inputs, self.inputs, self.model.name)  # every input has a source
        if self.objective_output is not None:
            if self.objective_terms is not None:
                raise DamperCasadiError(f"problem '{self.name}': give objective_terms or objective_output, not both")
            object.__setattr__(self, "objective_terms", SumOfSquares(output=self.objective_output))
        object.__setattr__(self, "objective_terms", Objective.of(self.objective_terms))
        for tb in self.term_bounds:
            if not (isinstance(tb, tuple) and len(tb) == 3 and isinstance(tb[0], Term)):
                raise DamperCasadiError(f"problem '{self.name}': term_bounds entries are (Term, lower, upper)")
        dyn_params = set(self.model.dynamics.param_names)
        bad = [f.name for f in self.free if f.name not in dyn_params]
        bad += [k for k in self.fixed if k not in dyn_params]
        if bad:
            raise DamperCasadiError(
                f"problem '{self.name}': model '{self.model.name}' has no parameter(s) {', '.join(bad)}; "
                f"parameters: {', '.join(sorted(dyn_params))}"
            )
        names = [f.name for f in self.free]
        if len(set(names)) != len(names):
            raise DamperCasadiError(f"problem '{self.name}': a free parameter is listed twice ({', '.join(names)})")
        for f in self.free:
            x0 = self.start_value(f)
            if not f.lower <= f.upper:
                raise DamperCasadiError(
                    f"problem '{self.name}': bounds of {f.name} are infeasible (lower {f.lower:g} > upper {f.upper:g})"
                )
            if not f.lower <= x0 <= f.upper:
                raise DamperCasadiError(
                    f"problem '{self.name}': start value of {f.name} = {x0:g} lies outside its bounds "
                    f"[{f.lower:g}, {f.upper:g}]"
                )
        if self.c2_le_c1:
            for lo, hi in self.ordered_pairs():
                if lo in names and hi not in names and self.value(hi) < self.free[names.index(lo)].lower:
                    raise DamperCasadiError(
                        f"problem '{self.name}': {lo} <= {hi} cannot hold: {hi} = {self.value(hi):g} is fixed below "
                        f"the lower bound of {lo} ({self.free[names.index(lo)].lower:g})"
                    )
        if self.transcription not in ("multiple_shooting", "single_shooting"):
            raise DamperCasadiError(
                f"problem '{self.name}': transcription={self.transcription!r}; allowed: multiple_shooting, single_shooting"
            )
        if self.hessian not in ("limited-memory", "exact"):
            raise DamperCasadiError(f"problem '{self.name}': hessian={self.hessian!r}; allowed: limited-memory, exact")
        self.check_step()
        if self.lap.n <= self.steps_per_interval:
            raise DamperCasadiError(
                f"problem '{self.name}': the lap has {self.lap.n} samples, fewer than one interval "
                f"of {self.steps_per_interval} steps"
            )
        self.bound_objective()  # every term finds what it needs (outputs, tyres, a static reference) now

    #: laps of at least this many RK4 steps are solved with the compiled step by default
    COMPILE_FROM_STEPS = 4000

    #: RK4 keeps every mode qualitatively right (decaying, |R(h lambda)| < 0.3) for
    #: |lambda| h <= 1.5; near 2.8 it stops damping at all, and an optimiser then exploits
    #: the integration error (a 2DOF roll fit once "found" a 500-fold lower ||dW|| there).
    MAX_LAMBDA_H = 1.5

    def ordered_pairs(self) -> list[tuple[str, str]]:
        """The ``(lo, hi)`` pairs of ``c2_le_c1`` (each knee law's ``(c2, c1)``, read from the
        topology's damper laws) in which at least one side is free."""
        names = {f.name for f in self.free}
        return [(lo, hi) for lo, hi in self.model.topology.ordered_parameter_pairs() if lo in names or hi in names]

    def fastest_mode(self, values: dict) -> float:
        """|lambda|max [1/s] of the model linearised about static equilibrium at ``values``."""
        from damper_casadi.analysis.linear import state_space

        return float(np.max(np.abs(np.linalg.eigvals(state_space(self.model, values).A))))

    def check_step(self) -> None:
        """Refuse bounds under which the RK4 step would misrepresent the fastest mode."""
        vals = self.start_values()
        for f in self.free:  # the stiffest corner of the box: most damping, least inertance
            kind = self.model.kind(f.name)
            if kind == "damping" and math.isfinite(f.upper):
                vals[f.name] = f.upper
            elif kind == "inertance":
                vals[f.name] = f.lower
        lam = self.fastest_mode(vals)
        h = self.lap.dt
        if lam * h > self.MAX_LAMBDA_H:
            raise DamperCasadiError(
                f"problem '{self.name}': at the upper damping bounds the fastest mode has |lambda| = {lam:.4g} 1/s, "
                f"too fast for the RK4 step of {h * 1000:.3g} ms (|lambda| h = {lam * h:.2f} > {self.MAX_LAMBDA_H}); "
                f"lower the damping bounds or use dt <= {self.MAX_LAMBDA_H / lam * 1000:.3g} ms"
            )

    # --- values ---------------------------------------------------------------------

    def value(self, name: str) -> float:
        if name in self.fixed:
            return float(self.fixed[name])
        return float(self.model.values[name])

    def start_value(self, f: FreeParameter) -> float:
        return float(f.initial) if f.initial is not None else self.value(f.name)

    def base_values(self) -> dict:
        vals = dict(self.model.values)
        vals.update({k: float(v) for k, v in self.fixed.items()})
        return vals

    def start_values(self) -> dict:
        vals = self.base_values()
        for f in self.free:
            vals[f.name] = self.start_value(f)
        return vals

    def simulate(self, values: dict | None = None):
        """Trajectory of the model over the problem's lap at ``values`` (SI; starting values by default)."""
        from damper_casadi.simulate import simulate

        vals = self.start_values()
        vals.update(values or {})
        lap, roads = self.fit_inputs()
        return simulate(self.model, lap, roads, vals, compiled=self.compile_mode(), inputs=self.inputs)

    def compile_mode(self) -> bool | None:
        """``True``: the RK4 step runs as compiled C, failures raise; ``None``: compiled when
        that can be done (the automatic choice for a long lap); ``False``: CasADi's virtual
        machine (see ``compiled``)."""
        if self.compiled is not None:
            return bool(self.compiled)
        from damper_casadi.codegen.build import have_compiler

        return None if self.lap.n - 1 >= self.COMPILE_FROM_STEPS and have_compiler() else False

    def use_compiled(self) -> bool:
        """Whether the RK4 step is to run as compiled C (see ``compiled``)."""
        return self.compile_mode() is not False

    def fit_inputs(self):
        """The lap (and roads) cut to a whole number of shooting intervals: what the NLP sees."""
        M = self.steps_per_interval
        n = ((self.lap.n - 1) // M) * M + 1
        if n == self.lap.n:
            return self.lap, self.roads
        lap = self.lap.window(0.0, self.lap.t[n - 1])
        return lap, None if self.roads is None else self.roads.head(n)

    def objective(self, values: dict | None = None) -> float:
        """The objective by plain simulation (see :meth:`objective_value`)."""
        return self.objective_value(values)

    @property
    def n_samples(self) -> int:
        """Samples the NLP sees (the lap cut to whole shooting intervals)."""
        return self.fit_inputs()[0].n

    def bound_objective(self):
        """The objective terms bound to this problem (built once, see
        :class:`~damper_casadi.nlp.objectives.BoundObjective`)."""
        if "bound" not in self._cache:
            from damper_casadi.nlp.objectives import BoundObjective

            self._cache["bound"] = BoundObjective(self, [t for t, _, _ in self.term_bounds])
        return self._cache["bound"]

    def term_values(self, values: dict | None = None, trajectory=None) -> dict[str, float]:
        """Each objective term's value (label -> value in its unit) by plain simulation."""
        bo = self.bound_objective()
        vals = self.start_values()
        vals.update(values or {})
        tr = trajectory if trajectory is not None else self.simulate(values)
        return {b.label: v for b, v in zip(bo.all, bo.evaluate(tr, vals))}

    def start_scales(self) -> list[float]:
        """Each objective term's value at the start: its natural scale in a weighted sum."""
        if "scales" not in self._cache:
            v = list(self.term_values().values())
            self._cache["scales"] = [max(abs(x), 1e-300) for x in v]
        return self._cache["scales"]

    def objective_value(self, values: dict | None = None) -> float:
        """The objective by plain simulation: one term's value (``||dW||`` [N] by default),
        or the weighted sum of several relative to their start values."""
        bo = self.bound_objective()
        v = list(self.term_values(values).values())
        return bo.reported(v[: len(bo.terms)], self.start_scales())

    # --- transcription ----------------------------------------------------------------

    def transcribe(self):
        from damper_casadi.nlp.transcription import Transcription

        return Transcription(self)

    def multistart(self, n: int, seed: int = 0, progress: Callable[[str], None] | None = None):
        """Solve from ``n`` Sobol starting points inside the bounds (and from the problem's own
        start), serially in this process; distinct local optima with basin counts
        (:class:`~damper_casadi.nlp.multistart.MultiStartResult`). For local processes or Dask,
        use :func:`damper_casadi.nlp.multistart.multistart` with a recipe."""
        from damper_casadi.nlp.multistart import multistart_problem

        return multistart_problem(self, n, seed, progress)

    def solve(self, progress: Callable[[str], None] | None = None, raise_on_failure: bool = False) -> FitResult:
        """Solve with Ipopt. A solve that does not reach Solve_Succeeded gives
        ``success=False`` with Ipopt's status and the last iterate (or raises
        :class:`SolveError` with ``raise_on_failure``)."""
        tr = self.transcribe()
        return tr.solve(progress=progress, raise_on_failure=raise_on_failure)


