"""FitProblem: the optimal damper/inerter fit as one multiple-shooting NLP solved by Ipopt.

Transcription: the lap's N steps of RK4 (step ``dt``, inputs held over each step) are cut
into K intervals of M steps. The state at the start of each interval (after the first,
which is the static equilibrium) is a decision variable; the continuity of the RK4
trajectory between intervals is an equality constraint; the free parameters are scaled
to O(1) by their starting values. The objective is the thesis's weight-transfer norm
(Eq. 4.11) squared, ``sum_i dW(t_i)^2``, divided by its starting value. CasADi gives
exact first derivatives (and, with ``hessian="exact"``, the exact Hessian of the
Lagrangian); one SX RK4 step is composed with ``mapaccum`` inside an interval and the
intervals with ``map`` (two threads); the lap and road enter as NLP parameters, never as
constants, so the graph does not grow with their values.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from damper_casadi.emit.dynamics import SX_OPTIONS
from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.lap import Lap
from damper_casadi.inputs.roads import INCH, WheelRoads

LBF_S_PER_IN = 4.4482216152605 / INCH  # N*s/m in one lbf*s/in


class SolveError(DamperCasadiError):
    """Ipopt did not converge; carries the status and the last iterate."""

    def __init__(self, message: str, result: "FitResult"):
        super().__init__(message)
        self.result = result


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


@dataclass
class FitResult:
    """Outcome of a fit: parameters in SI, objective, Ipopt's status, trajectories."""

    problem: str
    model: str
    success: bool
    status: str
    iterations: int
    wall_s: float
    params: dict
    initial_params: dict
    objective_dW_N: float
    initial_objective_dW_N: float
    fixed: dict = field(default_factory=dict)
    trajectory: object = None
    initial_trajectory: object = None
    multiple_shooting_dW_N: float | None = None
    timings: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    kinds: dict = field(default_factory=dict)  # parameter name -> quantity kind (damping, ...)
    objective_output: str = "dW"
    objective_unit: str = "N"

    @property
    def params_display(self) -> dict:
        """Values in the thesis's units: damping in lbf*s/in, knee velocity in in/s, inertance
        in kg, others in SI (by each parameter's kind, see :func:`display_value`)."""
        return {k: display_value(self.kinds.get(k, "unspecified"), v) for k, v in self.params.items()}

    def to_dict(self) -> dict:
        d = {
            "name": self.problem,
            "model": self.model,
            "success": self.success,
            "status": self.status,
            "objective_dW_N": self.objective_dW_N,
            "initial_objective_dW_N": self.initial_objective_dW_N,
            "objective_output": self.objective_output,
            "objective_unit": self.objective_unit,
            "params": dict(self.params),
            "kinds": dict(self.kinds),
            "initial_params": dict(self.initial_params),
            "params_display": {k: {"value": v[0], "unit": v[1]} for k, v in self.params_display.items()},
            "fixed": dict(self.fixed),
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "timings_s": dict(self.timings),
            "options": dict(self.options),
        }
        if self.multiple_shooting_dW_N is not None:
            d["multiple_shooting_dW_N"] = self.multiple_shooting_dW_N
        return d

    def plot(self, path=None):
        from damper_casadi.nlp.plots import plot_fit

        return plot_fit(self, path)


def display_value(kind: str, v: float) -> tuple[float, str]:
    """A value [SI] of a parameter of quantity ``kind`` in the thesis's units: damping in
    lbf*s/in, velocities in in/s, others in their SI unit."""
    from damper_casadi.params import KINDS

    if kind == "damping":
        return v / LBF_S_PER_IN, "lbf*s/in"
    if kind == "velocity":
        return v / INCH, "in/s"
    return v, KINDS.get(kind, ("", "SI", ""))[1]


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
    objective_output : str
        The model output whose sum of squares is minimised (``dW``, the thesis's lateral
        load transfer, by default).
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
    objective_output: str = "dW"

    def __post_init__(self) -> None:
        from damper_casadi.inputs.inputmap import resolve_sources

        resolve_sources(self.model.topology.inputs, self.inputs, self.model.name)  # every input has a source
        if self.objective_output not in self.model.dynamics.output_names:
            raise DamperCasadiError(
                f"problem '{self.name}': model '{self.model.name}' has no output '{self.objective_output}' to "
                f"minimise; outputs: {', '.join(self.model.dynamics.output_names)}"
            )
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
        """The norm of the objective output (||dW|| [N] by default) by plain simulation."""
        return self.simulate(values).norm(self.objective_output)

    # --- transcription ----------------------------------------------------------------

    def transcribe(self) -> "Transcription":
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


def load_transfer_sweep(problem: FitProblem, theta, x0, U, u_last):
    """The load transfer dW [N] at every sample (1 x N+1) of one RK4 sweep over the
    problem's lap, as a CasADi MX expression of the free parameters ``theta`` [SI], the
    initial state ``x0``, the inputs of each step ``U`` (nu x N) and the last input."""
    dyn = problem.model.dynamics
    names = list(dyn.param_names)
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(names)
    pfull = ca.MX(ca.DM(dyn.parameter_vector(problem.base_values())))
    for k, f in enumerate(problem.free):
        pfull[names.index(f.name)] = theta[k]
    x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar), ca.SX.sym("h")
    idx = dyn.output_index(problem.objective_output)
    step = ca.Function("dW_step", [x, u, p, h], [dyn.rk4_step(x, u, p, h), dyn.outputs(x, u, p)[idx]], SX_OPTIONS)
    X, Y = step.mapaccum("sweep", U.shape[1])(x0, U, pfull, problem.lap.dt)
    return ca.horzcat(Y, dyn.outputs(X[:, -1], u_last, pfull)[idx])


class Transcription:
    """The NLP of a FitProblem, multiple or single shooting (built once, solvable many times)."""

    def __init__(self, problem: FitProblem):
        t0 = time.perf_counter()
        self.problem = problem
        model = problem.model
        dyn = model.dynamics
        self.dyn = dyn
        self.free_names = [f.name for f in problem.free]
        names = list(dyn.param_names)
        self.free_idx = [names.index(n) for n in self.free_names]
        self.p_base = dyn.parameter_vector(problem.base_values())
        start = np.array([problem.start_value(f) for f in problem.free])
        self.scale = np.where(np.abs(start) > 0, np.abs(start),
                              np.array([max(abs(f.upper) if math.isfinite(f.upper) else 1.0, 1.0) * 0.1
                                        for f in problem.free]))
        self.z0 = start / self.scale
        self.lbz = np.array([f.lower for f in problem.free]) / self.scale
        self.ubz = np.array([f.upper for f in problem.free]) / self.scale
        from damper_casadi.simulate import drive_inputs

        lap = problem.lap
        self.single = problem.transcription == "single_shooting"
        M = problem.steps_per_interval
        K = (lap.n - 1) // M
        self.M, self.K, self.N = M, K, K * M
        Uall = drive_inputs(model, lap, problem.roads, problem.inputs)
        self.U = Uall[: self.N]  # N x nu (inputs of each step)
        self.u_last = Uall[self.N]
        self.h = lap.dt
        nx, nu, npar = dyn.nx, len(dyn.input_names), len(self.p_base)

        # one SX step returning the next state and the outputs the NLP needs at the step's start
        x = ca.SX.sym("x", nx)
        u = ca.SX.sym("u", nu)
        p = ca.SX.sym("p", npar)
        h = ca.SX.sym("h")
        y = dyn.outputs(x, u, p)
        extra = [y[dyn.output_index(problem.objective_output)]]
        self.travel_names = []
        if problem.wheel_travel is not None:
            from damper_casadi.symbolic import Spring

            for e in model.topology.elements:
                if isinstance(e, Spring):
                    self.travel_names.append(f"{e.name}.deflection")
                    extra.append(y[dyn.output_index(f"{e.name}.deflection")])
        step = ca.Function("step", [x, u, p, h], [dyn.rk4_step(x, u, p, h), ca.vertcat(*extra)], SX_OPTIONS)
        self.compile_error = None
        mode = problem.compile_mode()
        if mode is not False:
            from damper_casadi.codegen.build import maybe_compiled

            step, self.compile_error = maybe_compiled(step, required=mode is True)
        self.compiled = mode is not False and self.compile_error is None

        z = ca.MX.sym("z", len(self.free_names))
        Xs = ca.MX.sym("X", nx, 0 if self.single else K)
        Upar = ca.MX.sym("U", nu, self.N)
        x0par = ca.MX.sym("x0", nx)
        Jpar = ca.MX.sym("J0")
        pfull = ca.MX(ca.DM(self.p_base))
        for k, i in enumerate(self.free_idx):
            pfull[i] = self.scale[k] * z[k]
        if self.single:
            Xall, Y = step.mapaccum("sweep", self.N)(x0par, Upar, pfull, self.h)
            x_final = Xall[:, self.N - 1]
            g, lbg, ubg = [], [], []
        else:
            # M steps composed inside an interval, the K intervals mapped over two threads
            xm, um, pm, hm = ca.MX.sym("x", nx), ca.MX.sym("u", nu, M), ca.MX.sym("p", npar), ca.MX.sym("h")
            Xa, Ya = step.mapaccum("interval_steps", M)(xm, um, pm, hm)
            interval = ca.Function("interval", [xm, um, pm, hm], [Xa[:, -1], Ya])
            starts = ca.horzcat(x0par, Xs[:, : K - 1])
            Xend, Y = interval.map(K, "thread", 2)(starts, Upar, pfull, self.h)
            x_final = Xs[:, K - 1]
            g = [ca.vec(Xend - Xs)]
            lbg = [np.zeros(nx * K)]
            ubg = [np.zeros(nx * K)]
        # the last sample's load transfer, from the final shooting state and the last input
        ulast = ca.MX.sym("ulast", nu)
        dW_last = dyn.outputs(x_final, ulast, pfull)[dyn.output_index(problem.objective_output)]
        dW = ca.horzcat(Y[0, :], dW_last)
        J = ca.sumsqr(dW) / Jpar
        if problem.c2_le_c1:
            def value(n):  # a free parameter's scaled variable, or a fixed value
                if n in self.free_names:
                    k = self.free_names.index(n)
                    return self.scale[k] * z[k]
                return self.p_base[names.index(n)]

            for lo, hi in problem.ordered_pairs():
                g.append(value(lo) - value(hi))
                lbg.append([-np.inf])
                ubg.append([0.0])
        if self.travel_names:
            from damper_casadi.simulate import initial_state

            xs0 = initial_state(model, problem.start_values())
            y0 = np.array(dyn.outputs(xs0, np.zeros(nu), self.p_base)).ravel()
            stat = np.array([y0[dyn.output_index(nm)] for nm in self.travel_names])
            T = Y[1:, :] - ca.repmat(ca.DM(stat), 1, self.N)
            g.append(ca.vec(T))
            lim = float(problem.wheel_travel)
            lbg.append(-lim * np.ones(len(stat) * self.N))
            ubg.append(lim * np.ones(len(stat) * self.N))
        self.nlp = {
            "x": ca.vertcat(z, ca.vec(Xs)),
            "f": J,
            "g": ca.vertcat(*g) if g else ca.MX(0, 1),
            "p": ca.vertcat(ca.vec(Upar), ulast, x0par, Jpar),
        }
        self.lbg = np.concatenate([np.asarray(a, dtype=float).ravel() for a in lbg] or [np.zeros(0)])
        self.ubg = np.concatenate([np.asarray(a, dtype=float).ravel() for a in ubg] or [np.zeros(0)])
        self.nx, self.nu = nx, nu
        self.objective_fn = ca.Function("objective", [self.nlp["x"], self.nlp["p"]], [J])
        self.gradient_fn = ca.Function("gradient", [self.nlp["x"], self.nlp["p"]], [ca.gradient(J, self.nlp["x"])])
        self.build_s = time.perf_counter() - t0

    # --- helpers --------------------------------------------------------------------------

    def values_of(self, z) -> dict:
        vals = dict(self.problem.base_values())
        for k, n in enumerate(self.free_names):
            vals[n] = float(self.scale[k] * z[k])
        return vals

    def initial_guess(self, z, x0):
        """Shooting states from a simulation at ``z``."""
        p = self.p_base.copy()
        p[self.free_idx] = self.scale * np.asarray(z)
        sim = np.array(self.dyn.rk4_step.mapaccum(self.N)(x0, self.U.T, p, self.h))
        return sim[:, self.M - 1 :: self.M]

    def parameters(self, x0, J0) -> np.ndarray:
        return np.concatenate([self.U.T.ravel(order="F"), self.u_last, x0, [J0]])

    # --- solve ------------------------------------------------------------------------------

    def solve(self, progress=None, raise_on_failure=False) -> FitResult:
        from damper_casadi.simulate import initial_state

        prob = self.problem
        t_start = time.perf_counter()
        x0 = initial_state(prob.model, prob.start_values())
        init_traj = prob.simulate()
        J0 = max(init_traj.norm(prob.objective_output) ** 2, 1e-12)
        nX = 0 if self.single else self.nx * self.K
        X0 = np.zeros((self.nx, 0)) if self.single else self.initial_guess(self.z0, x0)
        w0 = np.concatenate([self.z0, X0.T.ravel()])
        lbx = np.concatenate([self.lbz, -np.inf * np.ones(nX)])
        ubx = np.concatenate([self.ubz, np.inf * np.ones(nX)])
        iters = []
        opts = {
            "ipopt": {
                "print_level": 0,
                "max_iter": prob.max_iter,
                "tol": prob.tol,
                "hessian_approximation": prob.hessian,
                "honor_original_bounds": "yes",
                "sb": "yes",
            },
            "print_time": False,
        }
        if progress is not None:
            opts["iteration_callback"] = _IterationReporter(
                "progress", self.nlp["x"].numel(), self.nlp["g"].numel(), self.nlp["p"].numel(), progress, iters
            )
        t1 = time.perf_counter()
        solver = ca.nlpsol(f"fit_{prob.name}", "ipopt", self.nlp, opts)
        pval = self.parameters(x0, J0)
        res = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, p=pval)
        t2 = time.perf_counter()
        st = solver.stats()
        status = st.get("return_status", "unknown")
        w = np.array(res["x"]).ravel()
        z = w[: len(self.free_names)]
        vals = self.values_of(z)
        ms_dW = math.sqrt(max(float(res["f"]), 0.0) * J0)
        finite = np.all(np.isfinite(w))
        if not finite or status == "Invalid_Number_Detected":
            status = "Invalid_Number_Detected"
        traj = None
        try:
            traj = prob.simulate(vals) if finite else None
        except DamperCasadiError:
            traj = None
        success = status == "Solve_Succeeded"
        result = FitResult(
            problem=prob.name,
            model=prob.model.name,
            success=success,
            status=status,
            iterations=int(st.get("iter_count", 0)),
            wall_s=time.perf_counter() - t_start + self.build_s,
            params={n: vals[n] for n in self.free_names},
            initial_params={f.name: prob.start_value(f) for f in prob.free},
            objective_dW_N=traj.norm(prob.objective_output) if traj is not None else float("nan"),
            initial_objective_dW_N=init_traj.norm(prob.objective_output),
            fixed={k: v for k, v in prob.base_values().items() if k not in self.free_names},
            trajectory=traj,
            initial_trajectory=init_traj,
            multiple_shooting_dW_N=ms_dW,
            timings={"build": self.build_s, "setup": t1 - t_start, "ipopt": t2 - t1,
                     "per_iteration": (t2 - t1) / max(int(st.get("iter_count", 0)), 1)},
            options={"hessian": prob.hessian, "transcription": prob.transcription, "compiled": bool(self.compiled),
                     **({"compile_error": self.compile_error} if self.compile_error else {}),
                     "steps_per_interval": self.M, "intervals": self.K,
                     "dt": self.h, "samples": self.N + 1},
            kinds={f.name: prob.model.kind(f.name) for f in prob.free},
            objective_output=prob.objective_output,
            objective_unit=self.dyn.output_units[self.dyn.output_index(prob.objective_output)],
        )
        if not success and raise_on_failure:
            raise SolveError(
                f"problem '{prob.name}': Ipopt did not converge ({status}) after {result.iterations} iterations; "
                f"last iterate {result.params}", result)
        return result


class _IterationReporter(ca.Callback):
    """Ipopt iteration callback: reports the objective each iteration."""

    def __init__(self, name, nx, ng, np_, report, store):
        ca.Callback.__init__(self)
        self.nx_, self.ng_, self.np_ = nx, ng, np_
        self.report = report
        self.store = store
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx_)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng_)
        if n == "lam_p":
            return ca.Sparsity.dense(self.np_)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        f = float(arg[1]) if len(arg) > 1 else float("nan")
        self.store.append(f)
        self.report(f"iteration {len(self.store):3d}: objective {f:.6g} (scaled)")
        return [0]
