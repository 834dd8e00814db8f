"""FitProblem: the optimal damper/inerter fit (what is asked, checked); its NLP is built by
:mod:`damper_casadi.fit.transcription`, its objective terms live in
:mod:`damper_casadi.fit.objectives`, its outcome in :mod:`damper_casadi.fit.result`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from damper_casadi.errors import DamperCasadiError, StepError
from damper_casadi.fit.result import (  # noqa: F401 (re-exported)
    LBF_S_PER_IN,
    REPORT_CHECKED,
    STEP_HALVING_RTOL,
    FitResult,
    SolveError,
    display_value,
)
from damper_casadi.inputs.lap import Lap
from damper_casadi.inputs.roads import WheelRoads

if TYPE_CHECKING:
    from damper_casadi.catalog import Model
    from damper_casadi.fit.spec import FitSpec

#: the polish's own iteration cap (Newton from a nearby start needed 4-20 where measured; the first solve's
#: ``max_iter`` caps L-BFGS alone)
POLISH_MAX_ITER = 50
#: how an implicit step is differentiated (FitProblem.step_derivatives)
STEP_DERIVATIVES = ("implicit", "unrolled")
#: the NLP's Hessian: Ipopt's L-BFGS, the exact one (second-order sweeps), or for sums of squares
#: Gauss-Newton's J'J from the exact Jacobian of the residuals (one fused tangent sweep per point)
HESSIANS = ("limited-memory", "exact", "gauss-newton")
#: Ipopt statuses after which an L-BFGS solve is polished with the exact Hessian (``polish``):
#: stops near an optimum that a Newton step finishes, not failures of the problem itself
POLISH_STATUSES = ("Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded", "Search_Direction_Becomes_Too_Small",
                   "Restoration_Failed", "Error_In_Step_Computation", "Maximum_CpuTime_Exceeded",
                   "Maximum_WallTime_Exceeded")


def _on_chosen_step(method):
    """A FitProblem method that, with ``auto_step``, runs on :meth:`FitProblem.checked` (the
    problem on the step its fits take), the step chosen first where it was not yet."""
    import functools

    @functools.wraps(method)
    def on_step(self, *args, **kwargs):
        chosen = self.checked() if self.auto_step else self
        return method(chosen, *args, **kwargs)

    return on_step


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
    """A damper or inerter fit, built and ready to solve.

    Built from a :class:`~damper_casadi.fit.spec.FitSpec` (``build_problem``, ``load_problem``:
    the problem file's defaults, radau2 and single shooting on an automatic step) or directly
    in Python, where its own defaults are 0.2's (RK4, multiple shooting, the lap's step) so
    that scripts written against it keep their numbers. Building simulates nothing: the step
    is checked by :meth:`checked`, the first stage of :meth:`solve`.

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
        What the fit minimises (:mod:`damper_casadi.fit.objectives`): by default the
        thesis's ``||dW||``; an output's name minimises that output's sum of squares.
    objective_output : str, optional
        Shorthand for ``objective_terms=SumOfSquares(output=...)``.
    term_bounds : tuple of (Term, lower, upper)
        Terms held within bounds (in their units) as constraints: the epsilon constraints
        of a Pareto front.
    own_constraints : tuple of (name, function)
        Your own constraints in Python (:meth:`subject_to`,
        :mod:`damper_casadi.fit.own_constraints`).
    integrator : {"rk4", "radau2", "sdirk2"}
        The fixed-step integrator of the lap (:mod:`damper_casadi.emit.integrators`): RK4,
        whose stability bounds the damping, or an L-stable implicit method whose step is
        checked for accuracy instead.
    newton_iterations : int
        Newton iterations per step of an implicit integrator.
    step_derivatives : {"implicit", "unrolled"}
        How the compiled lap sweeps (single shooting on a long lap) take an implicit step and
        its derivatives: ``"implicit"`` iterates every step's stage equations to a residual of
        :data:`~damper_casadi.compiled.lap_sweep.STAGE_TOL` (``newton_iterations`` with
        ``newton_jacobian``, then full Newton as far as needed), stores the stages, and
        differentiates by the implicit function theorem at them (one factorisation per step for
        the tangent, adjoint and second-order sweeps: a fraction of the generated C, compiled in
        seconds); ``"unrolled"`` takes the fixed ``newton_iterations`` and differentiates through
        them. CasADi's graphs (the virtual machine of a short lap, multiple shooting) cannot
        iterate to convergence and always take the fixed iterations.
    initial_state : {"equilibrium", "rest"}
        Start in the equilibrium under the lap's first inputs (its initial cornering,
        braking and road heights), or at rest with zero inputs as the thesis did, so that
        the first half second is a step response no car on track sees.
    settle : float
        The objective skips the lap's first ``settle`` seconds [s].
    damper_constraints : DamperConstraints, optional
        What a real damper can do, imposed on every damper law
        (:mod:`damper_casadi.fit.damper_constraints`).
    ipopt_options : tuple of (name, value)
        Extra Ipopt options (e.g. a small ``mu_init`` and ``bound_push`` for a start that is
        already near an optimum, as the Pareto chains use).
    hessian : {"limited-memory", "exact", "gauss-newton"}
        Ipopt's limited-memory (L-BFGS) Hessian, the exact one, or, for an objective of sums of
        squares in single shooting, the Gauss-Newton Hessian ``2 J'J`` of the residuals' exact
        Jacobian (:class:`~damper_casadi.compiled.lap_sweep.GaussNewtonSweep`: the lap runs
        compiled, a fused tangent sweep per point gives the gradient and the Hessian).
    transcription : {"multiple_shooting", "single_shooting"}
        Multiple shooting (interval start states are decision variables) or the reduced
        problem in the free parameters alone, one RK4 sweep with its exact adjoint gradient.
    compiled : bool or None
        Evaluate the lap as generated C, compiled once with the system compiler and kept in
        the build cache (:mod:`damper_casadi.codegen`). Single shooting without per-sample
        constraints runs the whole lap, its adjoint gradient (and for ``hessian="exact"`` its
        tangent and second-order adjoint sweeps) as one C call each
        (:mod:`damper_casadi.compiled.lap_sweep`); otherwise the step and its derivatives are
        compiled and composed by CasADi. The first solve of a model pays the compilation
        (seconds for RK4, a minute or two for radau2's second derivatives), later ones load
        the cached library. ``None`` (the default) compiles when a C compiler is found and
        the lap has at least :attr:`COMPILE_FROM_STEPS` steps (see benchmarks/bench_fit.py).
    compile_from_steps : int, optional
        That least number of steps for this problem (0: compiled on every lap, where an exact
        Hessian on a short lap would take minutes in CasADi's virtual machine); ``None``:
        :attr:`COMPILE_FROM_STEPS`. A problem file's ``[solver] compile = "always"``.
    max_iter : int
    tol : float
        Ipopt's tolerance on the scaled NLP.
    polish : bool
        When an L-BFGS solve stops short of ``Solve_Succeeded`` (at Ipopt's acceptable level,
        out of iterations, a search direction too small), re-solve from its last iterate with
        the exact Hessian (:data:`POLISH_STATUSES`): L-BFGS's stop on a short lap depends on
        the last bits of the arithmetic, Newton's from near the optimum does not. The result
        says so (``options["polish"]``).
    report : bool or "checked"
        ``False``: the solve's result is the optimum only (Ipopt's status, the parameters and
        the objective terms of the NLP's own sweep there), without the trajectories, the step
        checks and the modes a result reports: a multi-start's window solve, whose optimum only
        seeds a checked solve of the whole lap (the result says so: ``options["report"]``).
        ``"checked"`` (:data:`~damper_casadi.fit.result.REPORT_CHECKED`): the optimum
        simulated and its step checked as in a full result (a failed check fails the fit), the
        start not simulated (its terms from the NLP's own sweep) and no modes: a batch's row,
        which keeps the optimum's values only (about a fifth of a full-car solve on the whole lap).
    origin : dict
        Where the problem came from (set by the problem-file reader: ``problem``,
        ``problem_file``, ``lap_file``, ``quick``); recorded in results with
        :meth:`provenance`.
    threads : int
        Threads for the directions of a compiled sweep's derivatives (the exact Hessian's one
        per free parameter, an epsilon constraint's rows); 1 or 2 give the same numbers.
    auto_step : bool
        Choose the step (a problem file's ``dt = "auto"``): where the step fails its check, the
        lap and roads are resampled onto half of it until it passes (down to ``step_floor``),
        and where the optimum moves by more than :data:`STEP_HALVING_RTOL` at h/2, :meth:`solve`
        solves again on half the step from it. One :class:`StepNote` warning says so; the
        steps and why are in ``origin["step"]`` and the result's provenance.
    step_floor : float
        The shortest step ``auto_step`` may take [s] (0: the lap's step over
        2**:data:`AUTO_STEP_HALVINGS`).
    halve_at_optimum : bool
        With ``auto_step``, solve again on half the step where the optimum moves at h/2 (off by
        default: a solve, the points of a front, a sweep or a multi-start are compared with each
        other, so they keep one step, the one the check chose, and report the h/2 difference).
    """

    name: str
    model: Model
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
    compile_from_steps: int | None = None  # None: COMPILE_FROM_STEPS
    max_iter: int = 200
    tol: float = 1e-8
    description: str = ""
    inputs: dict = field(default_factory=dict)
    objective_terms: object = None
    objective_output: str | None = None
    term_bounds: tuple = ()
    own_constraints: tuple = ()
    integrator: str = "rk4"
    newton_iterations: int = 3
    initial_state: str = "equilibrium"
    settle: float = 0.0
    ipopt_options: tuple = ()
    newton_jacobian: str = "frozen"
    step_derivatives: str = "implicit"
    damper_constraints: object = None
    polish: bool = True
    threads: int = 2
    report: bool | str = True
    auto_step: bool = False
    step_floor: float = 0.0
    halve_at_optimum: bool = False
    origin: dict = field(default_factory=dict)
    spec: FitSpec | None = field(default=None, compare=False, repr=False)  # the FitSpec it was built from
    _cache: dict = field(default_factory=dict, init=False, compare=False, repr=False)

    def __repr__(self) -> str:
        free = ", ".join(f"{f.name} in [{f.lower:g}, {f.upper:g}]" for f in self.free)
        return (f"FitProblem({self.name!r}, model={self.model.name!r}, free=[{free}], lap={self.lap!r}, "
                f"integrator={self.integrator!r}, transcription={self.transcription!r})")

    def __post_init__(self) -> None:
        from damper_casadi.fit.objectives import Objective, SumOfSquares, Term
        from damper_casadi.inputs.inputmap import resolve_sources

        resolve_sources(self.model.topology.inputs, self.inputs, self.model.name)  # every input has a source
        if self.objective_output is not None:
            own = Objective.of(SumOfSquares(output=self.objective_output))
            # (dataclasses.replace of a problem built from objective_output passes both, the same)
            if self.objective_terms is not None and Objective.of(self.objective_terms) != own:
                raise DamperCasadiError(f"problem '{self.name}': give objective_terms or objective_output, not both")
            object.__setattr__(self, "objective_terms", own)
        object.__setattr__(self, "objective_terms", Objective.of(self.objective_terms))
        for tb in self.term_bounds:
            if not (isinstance(tb, tuple) and len(tb) == 3 and isinstance(tb[0], Term)):
                raise DamperCasadiError(f"problem '{self.name}': term_bounds entries are (Term, lower, upper)")
        from damper_casadi.fit.own_constraints import check_own

        object.__setattr__(self, "own_constraints", check_own(self.own_constraints))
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
            if not self.ordered_pairs():
                raise DamperCasadiError(
                    f"problem '{self.name}': c2_le_c1 = true, but no damper law of model '{self.model.name}' has an "
                    f"ordered pair of slopes with a free side (a knee law's c2 <= c1); remove it, or free such a slope")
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
        from damper_casadi.emit.integrators import check_integrator
        from damper_casadi.simulate import INITIAL_STATES

        check_integrator(self.integrator, self.newton_iterations, f"problem '{self.name}': integrator")
        from damper_casadi.emit.integrators import check_jacobian

        check_jacobian(self.newton_jacobian, f"problem '{self.name}': newton_jacobian")
        if self.step_derivatives not in STEP_DERIVATIVES:
            raise DamperCasadiError(f"problem '{self.name}': step_derivatives = {self.step_derivatives!r}; allowed: "
                                    f"{', '.join(STEP_DERIVATIVES)}")
        from damper_casadi.fit.damper_constraints import DamperConstraints

        if self.damper_constraints is not None and not isinstance(self.damper_constraints, DamperConstraints):
            raise DamperCasadiError(f"problem '{self.name}': damper_constraints must be a DamperConstraints")
        if self.damper_constraints is not None and self.damper_constraints.active:
            from damper_casadi.symbolic import Damper

            if not any(isinstance(e, Damper) for e in self.model.topology.elements):
                raise DamperCasadiError(f"problem '{self.name}': damper constraints are set, but model "
                                        f"'{self.model.name}' has no damper to constrain; remove them")
        if self.initial_state not in INITIAL_STATES:
            raise DamperCasadiError(f"problem '{self.name}': initial_state = {self.initial_state!r}; allowed: "
                                    f"{', '.join(INITIAL_STATES)}")
        if isinstance(self.settle, bool) or not isinstance(self.settle, (int, float)) or not math.isfinite(self.settle) \
                or self.settle < 0:
            raise DamperCasadiError(f"problem '{self.name}': settle = {self.settle!r} s must be a number >= 0")
        if self.settle >= self.lap.duration:
            raise DamperCasadiError(f"problem '{self.name}': the settling window of {self.settle:g} s is not shorter "
                                    f"than the lap ({self.lap.duration:g} s): nothing would be left to optimise")
        if self.hessian not in HESSIANS:
            raise DamperCasadiError(f"problem '{self.name}': hessian={self.hessian!r}; allowed: {', '.join(HESSIANS)}")
        if not (self.report is True or self.report is False or self.report == REPORT_CHECKED):
            raise DamperCasadiError(f"problem '{self.name}': report = {self.report!r}; allowed: True, False, \"checked\"")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1:
            raise DamperCasadiError(f"problem '{self.name}': threads = {self.threads!r} must be a whole number >= 1")
        if self.lap.n <= self.steps_per_interval:
            raise DamperCasadiError(
                f"problem '{self.name}': the lap has {self.lap.n} samples, fewer than one interval "
                f"of {self.steps_per_interval} steps"
            )
        self.bound_objective()  # every term finds what it needs (outputs, tyres, a static reference) now

    #: laps of at least this many RK4 steps are solved with the compiled step by default
    COMPILE_FROM_STEPS = 4000

    def ordered_pairs(self) -> list[tuple[str, str]]:
        """The ``c2_le_c1`` pairs with a free side.

        The ``(lo, hi)`` pairs of ``c2_le_c1`` (each knee law's ``(c2, c1)``, read from the
        topology's damper laws) in which at least one side is free."""
        names = {f.name for f in self.free}
        return [(lo, hi) for lo, hi in self.model.topology.ordered_parameter_pairs() if lo in names or hi in names]

    def stiffest_values(self) -> dict:
        """The values at the stiffest corner of the bounds.

        The problem's values with every free damping at its upper bound and every free
        inertance at its lower bound: the stiffest corner of the box (the other free
        parameters at their values before the fit, whatever the start)."""
        from damper_casadi.analysis.rootlocus import rate_parameters

        law = rate_parameters(self.model)
        vals = self.base_values()  # not the start: the check holds for every start of a multi-start
        for f in self.free:
            kind = self.model.kind(f.name)
            # a damper law's slopes, and its forces (a free-form curve), at their most
            if (kind == "damping" or (kind == "force" and f.name in law)) and math.isfinite(f.upper):
                vals[f.name] = f.upper
            elif kind == "inertance":
                vals[f.name] = f.lower
        return vals

    def mixed_values(self) -> dict | None:
        """The values at the sharpest knee the bounds allow.

        :meth:`stiffest_values` with each free rest slope of a damper law (a knee's ``c1``)
        at its lower bound, its high-speed slope staying at its upper: the sharpest knee the
        bounds allow, where a simplified Newton iteration is hardest (None when no law has a
        free rest slope)."""
        import sympy as sp

        from damper_casadi.symbolic.elements import Damper

        free = {f.name: f for f in self.free}
        vals, moved = self.stiffest_values(), False
        for e in self.model.topology.elements:
            for lo, _hi in (getattr(e.law, "high_speed_pairs", None) or ()) if isinstance(e, Damper) else ():
                if isinstance(lo, sp.Symbol) and lo.name in free and vals[lo.name] != free[lo.name].lower:
                    vals[lo.name] = free[lo.name].lower
                    moved = True
        return vals if moved else None

    def checked(self) -> "FitProblem":
        """This problem on a step that passes its check.

        This problem on a step that passes its check: the explicit, cached stage that
        :meth:`solve` and :meth:`transcribe` begin with (building a problem simulates nothing).
        With ``auto_step`` the lap and roads are resampled onto half the step until the check
        passes (a :class:`StepNote` says so); otherwise the step is checked as it is.

        Returns
        -------
        FitProblem
            ``self`` where the step passes as it is, else a copy on the chosen step (its
            ``origin["step"]`` records the steps tried and why).

        Raises
        ------
        StepError
            The step (or, with ``auto_step``, the shortest step allowed) fails its check."""
        import dataclasses

        if "checked" in self._cache:
            return self._cache["checked"]
        out = self
        if self.auto_step:
            try:
                self.check_step()
            except StepError:  # halved on a copy: this problem's lap stays what it is
                out = dataclasses.replace(self)
                if "scales" in self._cache:  # a re-solve's weighted objective: its first start's
                    out._cache["scales"] = self._cache["scales"]
            out._choose_step()  # (the checks it repeats are memoised)
            out._cache["checked"] = out
        else:
            self.check_step()
        self._cache["checked"] = out
        return out

    def check_step(self) -> None:
        """Refuse a step that would misrepresent the dynamics under these bounds.

        Refuse bounds under which the step would misrepresent the dynamics: for RK4 its
        stability at the fastest mode; for an implicit method its accuracy on the oscillatory
        modes, and a window of the lap integrated at h and h/2 (:func:`check_step_at`), at the
        stiffest corner of the bounds and, for knee-type laws, at the mixed corner too (each
        low-speed slope low, each high-speed slope high: the sharpest knee crossings, where a
        frozen Newton Jacobian converges worst). A failure that full Newton would pass says so
        and names ``newton_jacobian = "full"``. The corners do not depend on the start, so the
        check is done once per problem and car in a process (:data:`_STEP_CHECKS`): every start
        of a multi-start, every ``dataclasses.replace`` of the problem finds it there.

        Raises
        ------
        StepError
            Naming the step, the corner and a fix the user can follow."""
        digest = self._step_check_key()
        key = (id(self.model), digest)
        if key in _STEP_CHECKS:
            found = _STEP_CHECKS[key][1]
            if found is not None:
                raise found
            return
        if digest in _TRUSTED_PASSES:  # passed in the process that handed this problem to this one
            _STEP_CHECKS[key] = (self.model, None)
            return
        try:
            self._check_step_corners()
        except StepError as e:
            _STEP_CHECKS[key] = (self.model, e)
            raise
        _STEP_CHECKS[key] = (self.model, None)

    def _choose_step(self) -> None:
        """``auto_step``: :meth:`check_step`, the lap and roads resampled onto half the step
        until it passes (down to ``step_floor``; by default the first step over
        2**:data:`AUTO_STEP_HALVINGS`); one :class:`StepNote` says so, ``origin["step"]``
        records the steps and why.

        Raises
        ------
        StepError
            The floor fails too."""
        import warnings

        first = self.lap.dt
        floor = self.step_floor if self.step_floor > 0 else first / 2 ** AUTO_STEP_HALVINGS
        why: list[str] = []
        while True:
            try:
                self.check_step()
                break
            except StepError as e:
                why.append(f"{self.integrator} at {_ms(e.dt)} {e.short}")
                dt = self.lap.dt / 2
                if dt < floor * (1 - 1e-9):
                    raise StepError(f"{e}; dt = \"auto\" halved the step from {_ms(first)} to {_ms(self.lap.dt)}, the "
                                    f"floor, and it still fails: narrow the damping bounds, or give a shorter dt by "
                                    f"hand", self.lap.dt, e.short) from None
            lap, roads = resampled_inputs(self.lap, self.roads, dt)
            spi = max(1, int(round(self.steps_per_interval * self.lap.dt / lap.dt)))
            for k, v in (("lap", lap), ("roads", roads), ("steps_per_interval", spi)):
                object.__setattr__(self, k, v)
            self._cache.pop("bound", None)  # its data were sampled on the longer step
        step = dict(self.origin.get("step") or {})
        if why:
            warnings.warn(f"problem '{self.name}': {why[-1]}: solving at {_ms(self.lap.dt)}", StepNote, stacklevel=2)
            step["halved_because"] = list(step.get("halved_because") or []) + why
        step.setdefault("halved_because", [])
        step.update(auto=True, first_s=step.get("first_s", first), chosen_s=self.lap.dt, floor_s=floor)
        object.__setattr__(self, "step_floor", floor)
        object.__setattr__(self, "origin", {**self.origin, "step": step})

    def checked_output(self) -> str | None:
        """The output the step check compares at h and h/2.

        The output whose norm the step check compares at h and h/2: the objective's own where
        it is one output's sum of squares (``objective_output``, or a problem file's ``[objective]
        output``), else None (the load transfer ``dW``, or the model's first output)."""
        if self.objective_output is not None:
            return self.objective_output
        terms = getattr(self.objective_terms, "terms", None) or ()
        outs = [getattr(t, "output", None) for t in terms]
        return outs[0] if len(outs) == 1 and isinstance(outs[0], str) else None

    def _step_check_key(self) -> bytes:
        """What :meth:`check_step` depends on: the model (its name, options, parameter values,
        elements and a model file's bytes), its corner values, the step and its options, and the
        lap's and roads' samples the check reads (the first second: a multi-start's window shares
        its lap's check). The same in every process (:func:`passed_step_checks`); this process's
        verdicts are keyed on it with the model's identity too."""
        import hashlib

        h = hashlib.sha256()
        lap, roads = self.fit_inputs() if self.lap.n > self.steps_per_interval else (self.lap, self.roads)
        mixed = self.mixed_values()
        m = self.model  # (the car by content: a worker process builds its own from the same spec)
        src = getattr(getattr(m, "source", None), "path", None)  # a model file: its bytes, as it reads them
        if src is not None and Path(src).is_file():
            h.update(Path(src).read_bytes())
        h.update(repr((m.name, sorted(m.options.items()), sorted(m.parameters.values.items()), m.params_ref,
                       [(type(e).__name__, getattr(e, "name", ""), type(getattr(e, "law", None)).__name__)
                        for e in m.topology.elements], self.integrator, self.newton_iterations,
                       self.newton_jacobian, self.initial_state, self.checked_output(),
                       sorted(self.inputs.items()), sorted(self.stiffest_values().items()),
                       None if mixed is None else sorted(mixed.items()), lap.dt,
                       [f.name for f in self.signal_filters()])).encode())
        n = _check_window(lap)[1]  # check_step_at reads the first second only
        h.update(repr(n).encode())
        for a in (lap.t, lap.ay, lap.ax, lap.az, lap.speed):
            if a is not None:
                h.update(np.asarray(a, dtype=np.float64)[:n].tobytes())
        heights = roads.heights if roads is not None else {}
        for k in sorted(heights):
            h.update(k.encode())
            h.update(np.asarray(heights[k], dtype=np.float64)[:n].tobytes())
        return h.digest()

    def _check_step_corners(self) -> None:
        """:meth:`check_step`'s work, at each corner in turn."""
        from damper_casadi.emit.integrators import IMPLICIT

        # (a lap shorter than one interval is refused after this check, by name)
        lap, roads = self.fit_inputs() if self.lap.n > self.steps_per_interval else (self.lap, self.roads)
        corners = [(self.stiffest_values(), "at the upper damping bounds")]
        mixed = self.mixed_values() if self.integrator in IMPLICIT else None
        if mixed is not None:
            corners.append((mixed, "at the mixed damping corner (each low-speed slope at its lower bound, each "
                                   "high-speed slope at its upper)"))
        half = _ms(lap.dt / 2)
        fix = (f"use a shorter step ([lap] dt = \"{half}\" in the problem file, or --dt {half.replace(' ', '')} on "
               f"the command line), or let the fit choose it (dt = \"auto\", --dt auto)")
        kw: dict[str, Any] = dict(inputs=self.inputs, newton=self.newton_iterations, initial_state=self.initial_state,
                  output=self.checked_output(), what=f"problem '{self.name}'", fix=fix,
                  rk4_fix="use the L-stable integrator (integrator = \"radau2\" in [solver], the default of "
                          "problem files), lower the damping bounds, or use dt <= {dt} (or dt = \"auto\")")
        filters = self.signal_filters()
        if filters and self.integrator == "rk4":
            from damper_casadi.emit.filtered import fastest_pole

            fast = fastest_pole(filters)
            if fast * lap.dt > MAX_LAMBDA_H:
                raise StepError(
                    f"problem '{self.name}': the frequency weighting's filter has a pole of |lambda| = {fast:.4g} 1/s "
                    f"(ISO 2631-1's band limit at 100 Hz), too fast for the RK4 step of {_ms(lap.dt)} (|lambda| h = "
                    f"{fast * lap.dt:.2f} > {MAX_LAMBDA_H}); use the L-stable integrator (integrator = \"radau2\" in "
                    f"[solver]) or dt <= {MAX_LAMBDA_H / fast * 1000:.3g} ms (or dt = \"auto\")", lap.dt,
                    f"is unstable on the weighting filter (|lambda| h = {fast * lap.dt:.2f} > {MAX_LAMBDA_H})")
        for values, where in corners:
            try:
                check_step_at(self.model, values, self.integrator, lap, roads, where=where,
                              newton_jacobian=self.newton_jacobian, **kw)
            except StepError as e:
                if self.integrator not in IMPLICIT or self.newton_jacobian == "full":
                    raise
                try:  # is it the step, or its frozen Newton iterations?
                    check_step_at(self.model, values, self.integrator, lap, roads, where=where,
                                  newton_jacobian="full", **kw)
                except StepError:
                    raise e from None
                raise StepError(
                    f"{e}; with Newton converged (newton_jacobian = \"full\" in [solver]) the step passes here: "
                    f"the frozen Jacobian's {self.newton_iterations} iterations do not converge {where}; use "
                    f"newton_jacobian = \"full\" or narrower damping bounds", e.dt, e.short) from None

    def at_step(self, dt: float) -> "FitProblem":
        """The same problem on another step.

        The same problem on a step of ``dt`` [s]: the lap and roads resampled onto it
        (linear interpolation, so the inputs stay the same signals), the shooting intervals
        as long in seconds as before; its step is checked as any problem's.

        Parameters
        ----------
        dt : float
            The new step [s], shorter than the lap's.
        """
        import dataclasses

        lap, roads = resampled_inputs(self.lap, self.roads, dt)
        spi = max(1, int(round(self.steps_per_interval * self.lap.dt / lap.dt)))
        return dataclasses.replace(self, lap=lap, roads=roads, steps_per_interval=spi,
                                   origin={**self.origin, "step": {**(self.origin.get("step") or {}),
                                                                   "chosen_s": lap.dt}})

    def subject_to(self, constraint, name: str | None = None) -> "FitProblem":
        """This problem with a constraint of your own, written in Python.

        ``constraint(nlp)`` gets a :class:`~damper_casadi.fit.own_constraints.LapNLP` (the
        NLP's CasADi symbols: ``nlp.output(NAME)`` at every step, ``nlp.theta(NAME)``) and
        returns ``(expression, lower, upper)`` or a list of them (``None`` for an open side);
        every solve of the returned problem holds it, and the result's ``constraints`` says
        where it is active and with which multiplier.

        Parameters
        ----------
        constraint : callable
            ``LapNLP -> (expr, lower, upper)`` or a list of such triples.
        name : str, optional
            How the result names it (default: the function's name).
        """
        import dataclasses

        from damper_casadi.fit.own_constraints import check_own

        label = name if name is not None else getattr(constraint, "__name__", "constraint")
        own = check_own((*self.own_constraints, (label, constraint)))
        return dataclasses.replace(self, own_constraints=own)

    def signal_filters(self) -> tuple:
        """The signal filters the objective's and the constraints' terms need, each once.

        What :meth:`Term.filters <damper_casadi.fit.objectives.Term.filters>` of every term
        asks for (a frequency weighting's states), appended to :attr:`dynamics`."""
        if "filters" not in self._cache:
            seen: dict = {}
            terms = list(getattr(self.objective_terms, "terms", ()) or ()) + [t for t, _, _ in self.term_bounds]
            for t in terms:
                for f in t.filters(self.model):
                    seen.setdefault(f.name, f)
            self._cache["filters"] = tuple(seen.values())
        return self._cache["filters"]

    @property
    def dynamics(self):
        """What the fit integrates: the model's dynamics, with the terms' signal filters.

        The filters (:func:`damper_casadi.emit.filtered.filtered`) are appended where a term
        weights a signal in frequency; the state is then the model's ``[q; qd]`` with the
        filters' states beside."""
        filters = self.signal_filters()
        if not filters:
            return self.model.dynamics
        from damper_casadi.emit.filtered import filtered

        return filtered(self.model.dynamics, filters)

    @_on_chosen_step
    def start_state(self, values: dict | None = None):
        """The initial state at some parameter values.

        The initial state at ``values`` (start values by default): the equilibrium under the
        lap's first inputs, or at rest (``initial_state``); every signal filter at rest."""
        from damper_casadi.simulate import drive_inputs, start_state

        vals = self.start_values()
        vals.update(values or {})
        lap, roads = self.fit_inputs()
        U = drive_inputs(self.model, lap, roads, self.inputs)
        return self.dynamics.augment(start_state(self.model, vals, U[:1], self.initial_state))

    def objective_mask(self) -> np.ndarray:
        """1 at the samples the objective counts, 0 in the settling window."""
        lap, _ = self.fit_inputs()
        return (np.asarray(lap.t) >= lap.t[0] + self.settle - 1e-12).astype(float)

    # --- values ---------------------------------------------------------------------

    def value(self, name: str) -> float:
        """A parameter's value before the fit.

        A parameter's value before the fit [SI]: the problem's ``fixed`` value, else the
        model's parameter set's.

        Parameters
        ----------
        name : str
            A parameter of the model.
        """
        if name in self.fixed:
            return float(self.fixed[name])
        return float(self.model.values[name])

    def start_value(self, f: FreeParameter) -> float:
        """Where the fit starts a free parameter [SI]: its ``initial``, else :meth:`value`.

        Parameters
        ----------
        f : FreeParameter
            One of :attr:`free`.
        """
        return float(f.initial) if f.initial is not None else self.value(f.name)

    def base_values(self) -> dict:
        """Every parameter's value before the fit [SI]: the set's, with ``fixed`` over it."""
        vals = dict(self.model.values)
        vals.update({k: float(v) for k, v in self.fixed.items()})
        return vals

    def start_values(self) -> dict:
        """:meth:`base_values` with each free parameter at its start (:meth:`start_value`)."""
        vals = self.base_values()
        for f in self.free:
            vals[f.name] = self.start_value(f)
        return vals

    @_on_chosen_step
    def simulate(self, values: dict | None = None, own_step: bool = False, check: bool = True):
        """Trajectory of the model over the problem's lap at ``values``.

        Parameters
        ----------
        values : dict, optional
            Parameter values [SI] over :meth:`start_values` (default: the start).
        own_step : bool
            With an implicit integrator: ``False`` (default) its converged step (full Newton,
            as :func:`~damper_casadi.simulate.simulate` does); ``True`` the step the NLP itself
            takes in CasADi's graphs (``newton_iterations`` iterations with
            ``newton_jacobian``; the compiled sweeps of ``step_derivatives = "implicit"``
            iterate every step to convergence).
        check : bool
            Refuse a non-finite or physically impossible trajectory (see
            :func:`~damper_casadi.simulate.simulate`).
        """
        from damper_casadi.simulate import simulate

        vals = self.start_values()
        vals.update(values or {})
        lap, roads = self.fit_inputs()
        jac = self.newton_jacobian if own_step else "full"
        return simulate(self.model, lap, roads, vals, method=self.integrator, compiled=self.compile_mode(),
                        inputs=self.inputs, newton=self.newton_iterations, initial=self.initial_state,
                        newton_jacobian=jac, check=check, dynamics=self.dynamics)

    @_on_chosen_step
    def simulate_halved(self, values: dict | None = None):
        """The simulation on half the step, at the lap's own samples.

        :meth:`simulate` on a step of half the lap's (each input held over both halves), at
        the lap's own samples: what the step's error does to the objective.

        Parameters
        ----------
        values : dict, optional
            As :meth:`simulate`.
        """
        import dataclasses

        from damper_casadi.simulate import simulate

        vals = self.start_values()
        vals.update(values or {})
        lap, roads = self.fit_inputs()
        half, r_half = _halved(lap, roads)
        tr = simulate(self.model, half, r_half, vals, method=self.integrator, compiled=self.compile_mode(),
                      inputs=self.inputs, newton=self.newton_iterations, initial=self.initial_state,
                      newton_jacobian="full", check=True, dynamics=self.dynamics)
        return dataclasses.replace(tr, t=tr.t[::2], x=tr.x[::2], y=tr.y[::2], u=tr.u[::2])

    def provenance(self) -> dict:
        """What rebuilds this fit's car and inputs.

        What rebuilds this fit's car and inputs: the model reference, parameter set and
        build options, integrator, step, start, lap and the problem file (a result file records
        it, so ``export-c --fitted RESULT.json`` needs nothing else)."""
        m = self.model
        lap, _ = self.fit_inputs()
        ref = str(Path(m.source.path).resolve()) if m.source.path is not None else m.source.ref
        return {"model": ref, "params": m.params_ref, "options": dict(m.options),
                "convention": m.parameters.convention,
                "integrator": self.integrator, "newton_iterations": self.newton_iterations,
                "newton_jacobian": self.newton_jacobian, "dt_s": lap.dt,
                "step": dict(self.origin.get("step") or {"auto": self.auto_step, "chosen_s": lap.dt}),
                "initial_state": self.initial_state,
                "lap": {"name": lap.name, "source": lap.source, "duration_s": lap.duration, "samples": lap.n,
                        "jerk_limit": lap.meta.get("jerk_limit")},
                "problem": self.origin.get("problem", self.name), "problem_file": self.origin.get("problem_file"),
                "lap_file": self.origin.get("lap_file"), "quick": bool(self.origin.get("quick", False)),
                "overrides": dict(self.origin.get("overrides") or {})}

    def spec_record(self) -> dict:
        """The fit spec a result of this problem embeds.

        The :class:`~damper_casadi.fit.spec.FitSpec` this problem was built from, as a result
        file embeds it (``{}`` for a problem built in Python, or one whose car, integrator,
        bounds or objective were changed after it was built: no spec describes it then)."""
        spec = self.spec
        if spec is None:
            return {}
        from damper_casadi.fit.objectives import Objective

        same = (spec.integrator == self.integrator and spec.transcription == self.transcription
                and spec.initial_state == self.initial_state and spec.settle == self.settle
                and {n: (lo, hi) for n, (lo, hi, _) in spec.free.items()} == {f.name: (f.lower, f.upper)
                                                                             for f in self.free}
                and all(self.fixed.get(k) == v for k, v in spec.fixed.items() if k not in spec.free)
                and Objective.of(spec.objective) == self.objective_terms and not self.term_bounds
                and not self.own_constraints)
        if not same:
            return {}
        try:
            return spec.to_dict()
        except DamperCasadiError:  # a CallableTerm: no file can describe it
            return {}

    @property
    def implicit_derivatives(self) -> bool:
        """Whether the NLP's step is the converged implicit step, differentiated by the
        implicit function theorem (an implicit integrator with ``step_derivatives = "implicit"``)."""
        from damper_casadi.emit.integrators import IMPLICIT

        return self.integrator in IMPLICIT and self.step_derivatives == "implicit"

    def compile_mode(self) -> bool | None:
        """Whether the lap's step runs as compiled C.

        ``True``: the RK4 step runs as compiled C, failures raise; ``None``: compiled when
        that can be done (the automatic choice for a long lap); ``False``: CasADi's virtual
        machine (see ``compiled``)."""
        if self.compiled is not None:
            return bool(self.compiled)
        from damper_casadi.compiled.build import have_compiler

        least = self.COMPILE_FROM_STEPS if self.compile_from_steps is None else self.compile_from_steps
        return None if self.lap.n - 1 >= least and have_compiler() else False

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

    @_on_chosen_step
    def objective(self, values: dict | None = None, own_step: bool = False) -> float:
        """The objective by plain simulation (see :meth:`objective_value`).

        Parameters
        ----------
        values : dict, optional
            Parameter values [SI] over the start.
        own_step : bool
            On the NLP's own implicit step (what Ipopt sees) instead of the converged one.
        """
        return self.objective_value(values, own_step)

    @property
    def n_samples(self) -> int:
        """Samples the NLP sees (the lap cut to whole shooting intervals)."""
        return self.fit_inputs()[0].n

    def bound_objective(self):
        """The objective terms bound to this problem.

        The objective terms bound to this problem (built once, see
        :class:`~damper_casadi.fit.objectives.BoundObjective`)."""
        if "bound" not in self._cache:
            from damper_casadi.fit.objectives import BoundObjective

            self._cache["bound"] = BoundObjective(self, [t for t, _, _ in self.term_bounds])
        return self._cache["bound"]

    @_on_chosen_step
    def term_values(self, values: dict | None = None, trajectory=None) -> dict[str, float]:
        """Each objective term's value (label -> value in its unit) by plain simulation.

        Parameters
        ----------
        values : dict, optional
            Parameter values [SI] over the start.
        trajectory : Trajectory, optional
            The simulation at those values, when the caller has it already.
        """
        bo = self.bound_objective()
        vals = self.start_values()
        vals.update(values or {})
        tr = trajectory if trajectory is not None else self.simulate(values)
        return {b.label: v for b, v in zip(bo.all, bo.evaluate(tr, vals))}

    def start_scales(self, start_terms: dict | None = None) -> list[float]:
        """Each objective term's value at the start.

        Each objective term's value at the start: its natural scale in a weighted sum
        (``start_terms``: those values when the caller has simulated the start already)."""
        if "scales" not in self._cache:
            v = list((start_terms if start_terms is not None else self.term_values()).values())
            self._cache["scales"] = [max(abs(x), 1e-300) for x in v]
        return self._cache["scales"]

    @_on_chosen_step
    def objective_value(self, values: dict | None = None, own_step: bool = False, trajectory=None) -> float:
        """The objective by plain simulation.

        The objective by plain simulation: one term's value (``||dW||`` [N] by default),
        or the weighted sum of several relative to their start values (with ``own_step``, on
        the NLP's own implicit step rather than the converged one: what Ipopt sees; with
        ``trajectory``, of that simulation at ``values``, which the caller has already)."""
        bo = self.bound_objective()
        tr = trajectory if trajectory is not None else \
            self.simulate(values, own_step=True, check=False) if own_step else None
        v = list(self.term_values(values, trajectory=tr).values())
        return bo.reported(v[: len(bo.terms)], self.start_scales())

    # --- transcription ----------------------------------------------------------------

    def transcribe(self):
        """The NLP of this problem.

        The NLP of this problem (:class:`~damper_casadi.fit.transcription.Transcription`):
        built once per call; :meth:`solve` builds and solves it."""
        from damper_casadi.fit.transcription import Transcription

        return Transcription(self.checked())

    def confidence_bands(self, result, levels=None, progress=None) -> dict:
        """Each free parameter's band within 0.1 % and 1 % of an optimum.

        Within ``levels`` of ``result``'s optimal objective, the others at the optimum: the exact
        gradient's quadratic model, each end confirmed by simulating the lap there
        (:func:`damper_casadi.fit.confidence.confidence_bands`).

        Parameters
        ----------
        result : FitResult
            This problem's optimum.
        levels : sequence of float, optional
            The shares of the optimal objective (default 0.001 and 0.01).
        progress : callable, optional
            Called with a line per parameter.
        """
        from damper_casadi.fit.confidence import LEVELS, confidence_bands

        return confidence_bands(self, dict(result.params), LEVELS if levels is None else tuple(levels),
                                progress=progress)

    def solve(self, progress: Callable[[str], None] | None = None, raise_on_failure: bool = False) -> FitResult:
        """Solve the fit with Ipopt.

        Solve with Ipopt. A solve that does not reach Solve_Succeeded gives
        ``success=False`` with Ipopt's status and the last iterate (or raises
        :class:`SolveError` with ``raise_on_failure``).

        Parameters
        ----------
        progress : callable, optional
            Called with a line of text at each Ipopt iteration (and at a polish).
        raise_on_failure : bool
            Raise :class:`SolveError` instead of returning a failed result.

        Returns
        -------
        FitResult
        """
        from damper_casadi import interrupt

        if self.spec is not None and self.spec.clicks:
            raise DamperCasadiError(f"problem '{self.name}' fits the clicks of damper maps ([free] kind = \"click\"): "
                                    f"solve it with damper_casadi.click_search(problem) or 'damper-casadi solve "
                                    f"{self.name}'")
        if self.checked() is not self:
            return self.checked().solve(progress, raise_on_failure)
        try:
            res = self._solve_polished(progress)
            res = self._converge_newton(res, progress)
            res = self._halve_at_optimum(res, progress)
        except Exception:
            # a Ctrl-C whose KeyboardInterrupt surfaced inside a C call as another error (NumPy's
            # conversion of a CasADi DM: "SystemError: ... returned a result with an exception
            # set", once in five runs of the interrupt tests under load) is the interrupt
            interrupt.check(f"the solve of problem '{self.name}'")
            raise
        # a Ctrl-C that a CasADi call swallowed anywhere in the solve (the handler set the flag)
        interrupt.check(f"the solve of problem '{self.name}'")
        if not res.success and raise_on_failure:
            raise SolveError(f"problem '{self.name}': {res.failure_reason}; last iterate {res.params}", res)
        return res

    def started_at(self, params: dict) -> tuple:
        """The free parameters started at other values.

        :attr:`free` with each parameter started at ``params`` [SI] (a previous solve's
        optimum or last iterate), clipped into its bounds."""
        import dataclasses

        return tuple(dataclasses.replace(f, initial=min(max(params[f.name], f.lower), f.upper)) for f in self.free)

    def _solve_polished(self, progress) -> FitResult:
        """One solve at this step, polished where L-BFGS stopped short (see ``polish``)."""
        res = self.transcribe().solve(progress=progress, raise_on_failure=False)
        if self.polish and self.hessian != "exact" and res.status in POLISH_STATUSES and \
                all(math.isfinite(v) for v in res.params.values()):
            res = self._polish(res, progress)
        return res

    def _converge_newton(self, first: FitResult, progress) -> FitResult:
        """``auto_step`` (the fit chooses how to integrate): an optimum whose implicit step the
        NLP's frozen-Jacobian Newton iterations do not converge (``Step_Not_Converged``: a knee
        crossed inside a step) is solved again from
        itself with full Newton (``newton_jacobian = "full"``), whose step is the converged one;
        the result says so (``options["newton_retry"]``) and counts both solves."""
        import dataclasses

        from damper_casadi.emit.integrators import IMPLICIT

        if not self.auto_step or first.status != "Step_Not_Converged" or self.newton_jacobian != "frozen" \
                or self.integrator not in IMPLICIT or not all(math.isfinite(v) for v in first.params.values()):
            return first
        if progress is not None:
            progress(f"the optimum's {self.newton_iterations} frozen-Jacobian Newton iterations do not converge "
                     f"its step: solving again from it with full Newton")
        free = self.started_at(first.params)
        full = dataclasses.replace(self, free=free, newton_jacobian="full")
        full._cache["scales"] = list(self.start_scales())  # the same weighted objective
        res = full._solve_polished(progress)
        _keep_start(res, first)
        res.options["newton_retry"] = {"first_status": first.status, "first_iterations": first.iterations,
                                       "first_objective": first.objective}
        res.iterations += first.iterations
        res.wall_s += first.wall_s
        return res

    def _halve_at_optimum(self, first: FitResult, progress) -> FitResult:
        """``auto_step``: while an optimum's objective terms move by more than
        :data:`STEP_HALVING_RTOL` at h/2, solve again on half the step from it (down to
        ``step_floor``); the result keeps the first start and counts every solve."""
        import dataclasses

        prob, res = self, first
        while True:
            rel = (res.step_check or {}).get("halving_rel_diff")
            dt = prob.lap.dt / 2
            if not (prob.auto_step and prob.halve_at_optimum) or rel is None or not rel > STEP_HALVING_RTOL \
                    or dt < prob.step_floor * (1 - 1e-9) \
                    or res.status not in ("Solve_Succeeded", "Step_Not_Accurate") \
                    or not all(math.isfinite(v) for v in res.params.values()):
                break
            term = res.step_check.get("halving_term")
            if progress is not None:
                progress(f"the optimum's {term} at {_ms(prob.lap.dt)} is {pct(rel)} from half the step: solving "
                         f"again at {_ms(dt)} from it")
            free = prob.started_at(res.params)
            step = dict(prob.origin.get("step") or {})
            step["halved_because"] = list(step.get("halved_because") or []) + [
                f"{prob.integrator} at {_ms(prob.lap.dt)}: the optimum's {term} is {pct(rel)} from half the step"]
            finer = dataclasses.replace(prob.at_step(dt), free=free)
            finer.origin["step"] = {**step, "chosen_s": finer.lap.dt}
            iterations, wall = res.iterations, res.wall_s
            prob, res = finer, finer._solve_polished(progress)
            res.iterations += iterations
            res.wall_s += wall
        if res is first:
            return res
        res.initial_params = dict(first.initial_params)
        try:  # the first start's value, trajectory and signals on the final step, like for like
            start = {**prob.start_values(), **first.initial_params}
            tr0 = prob.simulate(start)
            bo = prob.bound_objective()
            terms = prob.term_values(start, trajectory=tr0)
            res.initial_terms = terms
            res.initial_objective = bo.reported(list(terms.values())[: len(bo.terms)], prob.start_scales())
            s0 = bo.signals(tr0.x, tr0.u, prob.dynamics.parameter_vector(start))
            res.initial_trajectory = tr0
            for i, sig in enumerate(res.term_signals.values()):
                sig["initial"] = s0[i]
        except DamperCasadiError:  # the start does not simulate on the final step: the start is the
            pass  # last step's (the previous optimum), as the result's trajectories say
        return res

    def _polish(self, first: FitResult, progress) -> FitResult:
        """The exact-Hessian re-solve from an L-BFGS stop's last iterate (see ``polish``): the
        same objective (its terms' scales are the original start's), the start moved to the
        last iterate; the result keeps the original start and counts both solves."""
        import dataclasses

        if progress is not None:
            progress(f"L-BFGS stopped with {first.status} after {first.iterations} iterations: "
                     "polishing from its last iterate with the exact Hessian")
        free = self.started_at(first.params)
        # a start already near the optimum: a small barrier parameter and bound push keep the
        # interior point from first walking away from it
        opts = dict(self.ipopt_options)
        opts.setdefault("mu_init", 1e-6)
        opts.setdefault("bound_push", 1e-8)
        opts.setdefault("bound_frac", 1e-8)
        second = dataclasses.replace(self, free=free, hessian="exact", polish=False, ipopt_options=tuple(opts.items()),
                                     max_iter=POLISH_MAX_ITER)
        second._cache["scales"] = list(self.start_scales())  # the same weighted objective
        res = second.transcribe().solve(progress=progress, raise_on_failure=False)
        _keep_start(res, first)
        res.options["polish"] = {"first_hessian": self.hessian, "first_status": first.status,
                                 "first_iterations": first.iterations, "first_objective": first.objective,
                                 "polish_iterations": res.iterations, "polish_status": res.status}
        res.options["hessian"] = f"{self.hessian}, polished exact"
        res.iterations += first.iterations
        res.wall_s += first.wall_s
        res.timings = {**{f"first_{k}": v for k, v in first.timings.items()}, **res.timings}
        return res


def _keep_start(res: FitResult, first: FitResult) -> None:
    """A re-solve's result ``res`` (a polish, a Newton retry) reports the start of the first
    solve ``first``: its parameters, objective, terms, trajectory and signals."""
    res.initial_params = dict(first.initial_params)
    res.initial_objective = first.initial_objective
    res.initial_terms = dict(first.initial_terms)
    res.initial_trajectory = first.initial_trajectory
    for label, sig in res.term_signals.items():
        if label in first.term_signals:
            sig["initial"] = first.term_signals[label]["initial"]


#: RK4 keeps every mode qualitatively right (decaying, |R(h lambda)| < 0.3) for |lambda| h <=
#: 1.5; near 2.8 it stops damping at all, and an optimiser then exploits the integration error
#: (a 2DOF roll fit once "found" a 500-fold lower ||dW|| there)
MAX_LAMBDA_H = 1.5
#: an implicit step must resolve every oscillatory mode: |lambda| h below this for each pole
#: whose damping ratio is under 0.9 (over-damped poles the L-stable step damps out, as the
#: physics does, whatever their speed)
MAX_OSCILLATORY_LAMBDA_H = 1.0
#: ... and the norm of the objective's output over a short window at h and h/2 must agree to
#: STEP_HALVING_RTOL (relative; defined in fit.result, where the same tolerance checks the
#: optimum at h/2 after a solve)


class StepNote(UserWarning):
    """One line saying that ``dt = "auto"`` halved a problem's step, and why (the command line
    prints it as ``damper-casadi: note: ...``)."""


#: the passed and failed step checks of this process (FitProblem.check_step): (id of the model,
#: the check's digest) -> (the model, kept alive so its id is not reused; None or the StepError)
_STEP_CHECKS: dict = {}
#: the digests of checks passed in the process that handed its problems to this one
#: (:func:`trust_step_checks`: a multi-start's worker processes)
_TRUSTED_PASSES: set = set()


def passed_step_checks() -> frozenset:
    """The digests of the step checks passed in this process.

    What a study hands to its worker processes with its problems (``ProblemRecipe.step_checks``),
    so that a worker does not repeat a check its parent passed on the same car, step, bounds and
    lap (about 0.7 s of a full-car worker's start)."""
    return frozenset(k[1] for k, v in _STEP_CHECKS.items() if v[1] is None)


def trust_step_checks(digests) -> None:
    """Take the step checks ``digests`` (:func:`passed_step_checks` of the parent process) as
    passed here."""
    _TRUSTED_PASSES.update(digests)
#: dt = "auto": the step halves from the problem's dt at most this many times (5 ms -> 0.625 ms)
AUTO_STEP_HALVINGS = 3
#: where an output's norm over the check's window is below this fraction of the other corner's, or
#: zero, the two steps are compared in absolute terms (an objective near zero: a flat road's body
#: acceleration) against this floor in the output's unit
ABSOLUTE_FLOOR = 1e-9


def _ms(h: float) -> str:
    """A step in milliseconds with up to four significant digits: ``"2.5 ms"``."""
    return f"{h * 1000:.4g} ms"


def pct(rel: float) -> str:
    """A relative difference as a percentage with two significant digits: ``"0.14 %"``."""
    x = rel * 100
    if not math.isfinite(x) or x >= 10:
        return f"{x:.0f} %"
    return f"{x:#.2g} %"


def _check_window(lap) -> tuple[float, int]:
    """The window of ``lap`` that :func:`check_step_at` integrates at h and h/2: its length
    [s] (the first second, or the whole of a shorter lap) and its number of samples."""
    t_end = min(lap.duration, 1.0)
    return t_end, int(round(t_end / lap.dt)) + 1


def check_step_at(model, values: dict, integrator: str, lap, roads, inputs=None, newton: int = 3,
                  initial_state: str = "rest", output: str | None = None, what: str = "the model",
                  where: str = "at these values", rk4_fix: str = "use dt <= {dt}",
                  newton_jacobian: str = "frozen", fix: str = "use a shorter dt") -> None:
    """Refuse a step that misrepresents the dynamics of ``model`` at ``values``: RK4 past its
    stability (|lambda| h > :data:`MAX_LAMBDA_H` at the fastest mode; ``rk4_fix`` names the
    way out, ``{dt}`` the longest stable step); an implicit step that cannot follow an
    oscillatory mode, or whose first second at h and h/2 disagrees (:data:`STEP_HALVING_RTOL`,
    on ``output``'s norm; an output whose norm is near zero is compared in absolute terms).
    Raises :class:`~damper_casadi.errors.StepError` naming ``what`` and ``where``, ending with
    ``fix``."""
    from damper_casadi.analysis.linear import state_space
    from damper_casadi.simulate import simulate

    lam = np.linalg.eigvals(state_space(model, values).A)
    h = lap.dt
    if integrator == "rk4":
        fast = float(np.max(np.abs(lam)))
        if fast * h > MAX_LAMBDA_H:
            raise StepError(
                f"{what}: {where} the fastest mode has |lambda| = {fast:.4g} 1/s, too fast for the RK4 step of "
                f"{_ms(h)} (|lambda| h = {fast * h:.2f} > {MAX_LAMBDA_H}): it would diverge; "
                + rk4_fix.format(dt=f"{MAX_LAMBDA_H / fast * 1000:.3g} ms"), h,
                f"is unstable {where} (|lambda| h = {fast * h:.2f} > {MAX_LAMBDA_H})")
        return
    zeta = -lam.real / np.maximum(np.abs(lam), 1e-300)
    osc = lam[(zeta < 0.9) & (np.abs(lam.imag) > 0)]
    if osc.size and np.max(np.abs(osc)) * h > MAX_OSCILLATORY_LAMBDA_H:
        w = float(np.max(np.abs(osc)))
        raise StepError(
            f"{what}: {where} a mode oscillates at {w / (2 * np.pi):.3g} Hz (|lambda| = {w:.4g} 1/s), too fast for "
            f"a {_ms(h)} step of {integrator} to follow (|lambda| h = {w * h:.2f} > "
            f"{MAX_OSCILLATORY_LAMBDA_H}); use dt <= {MAX_OSCILLATORY_LAMBDA_H / w * 1000:.3g} ms (or dt = \"auto\")",
            h, f"cannot follow a {w / (2 * np.pi):.3g} Hz mode {where}")
    # one window at h and at h/2
    t_end, n = _check_window(lap)
    win = lap.window(0.0, lap.t[n - 1])
    r_win = None if roads is None else roads.head(n)
    half, r_half = _halved(win, r_win)
    out = output or "dW"
    if out not in model.dynamics.output_names:
        out = model.dynamics.output_names[0]
    kw: dict[str, Any] = dict(method=integrator, newton=newton, inputs=inputs or {}, initial=initial_state,
              newton_jacobian=newton_jacobian, check=False)
    try:
        a = simulate(model, win, r_win, values, **kw).output(out)
        b = simulate(model, half, r_half, values, **kw).output(out)[::2][: a.size]
    except DamperCasadiError as e:
        raise StepError(f"{what}: the {integrator} step of {_ms(h)} fails {where}: {e}; {fix}", h,
                        f"fails {where}") from None
    # the objective's measure: the output's norm over the window (the states may differ more
    # where they matter less, e.g. a wheel's phase in a road bump)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    rel = abs(na - nb) / max(nb, ABSOLUTE_FLOOR)
    if not rel <= STEP_HALVING_RTOL:
        raise StepError(
            f"{what}: the {integrator} step of {_ms(h)} is not accurate {where}: the first {t_end:g} s at "
            f"h and h/2 differ by {pct(rel)} (||{out}||; allowed {pct(STEP_HALVING_RTOL)}); {fix}", h,
            f"is {pct(rel)} from half its step on the lap's first {t_end:g} s {where}")


def resampled_inputs(lap, roads, dt: float):
    """The lap and roads resampled onto a step of ``dt`` [s] (see :meth:`FitProblem.at_step`)."""
    new = lap.resample(dt)
    return new, None if roads is None else roads.resample(new.t)


def _halved(lap, roads):
    """The lap (and roads) on a grid of half the step, each input held over both half steps:
    the same zero-order-hold input, so a difference between the two runs is the step's error."""
    from damper_casadi.inputs.roads import WheelRoads

    n = lap.n
    t = lap.t[0] + 0.5 * lap.dt * np.arange(2 * n - 1)

    def hold(a):
        return None if a is None else np.repeat(np.asarray(a, dtype=float), 2)[: 2 * n - 1]

    half = Lap(t, hold(lap.ay), hold(lap.ax), hold(lap.az), hold(lap.speed), hold(lap.distance), hold(lap.curvature),
               hold(lap.x), hold(lap.y), lap.name, lap.source, lap.lap_time, dict(lap.meta))
    r = None if roads is None else WheelRoads(t, {k: hold(v) for k, v in roads.heights.items()}, roads.description)
    return half, r
