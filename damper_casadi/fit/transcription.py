"""The NLP of a :class:`~damper_casadi.fit.problem.FitProblem`: multiple or single shooting
over fixed steps of the problem's integrator (``rk4``, or the implicit ``radau2`` and
``sdirk2`` of :mod:`damper_casadi.emit.integrators`), the objective terms evaluated at every
sample, Ipopt.

Multiple shooting: the lap's N steps (step ``dt``, inputs held over each step) are cut
into K intervals of M steps. The state at the start of each interval (after the first,
which is the static equilibrium) is a decision variable; the continuity of the
trajectory between intervals is an equality constraint. Single shooting (the bundled
problems' default): the whole lap is one compiled forward, adjoint and second-order sweep
(:mod:`damper_casadi.compiled.lap_sweep`) called by Ipopt through a callback, with only the
free parameters as decision variables. Either way the free parameters are scaled
to O(1) by their starting values. The objective terms' per-sample contributions are
outputs of the step; the objective is divided by its starting value. CasADi gives exact
first derivatives (and, with ``hessian="exact"``, the exact Hessian of the Lagrangian);
one SX step is composed with ``mapaccum`` inside an interval and the intervals with
``map`` (two threads); the lap and road enter as NLP parameters, never as constants, so the
graph does not grow with their values.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import casadi as ca
import numpy as np

from damper_casadi.emit.dynamics import SX_OPTIONS
from damper_casadi.errors import DamperCasadiError
from damper_casadi.fit.damper_constraints import law_descriptions
from damper_casadi.fit.result import REPORT_CHECKED, FitResult, SolveError, environment, stop_times
from damper_casadi.fit.spec import embedded_lap

#: the relative distance allowed between an objective term of the NLP's own implicit step and of
#: the converged step at the optimum (the fit's step is fine where its Newton iterations converge:
#: 5e-6 at the quick grip optimum with c1 = 10 and c2 = 12000 N*s/m)
STEP_CONVERGED_RTOL = 1e-3
#: the L-BFGS pairs Ipopt keeps (its default is 6)
LBFGS_HISTORY = 20
#: the most step cuts of a Gauss-Newton fit's line search before Ipopt takes the trial point
GN_LINE_SEARCH_STEPS = 10
#: a Gauss-Newton fit's bounds' first multipliers are the objective's largest gradient component
#: at the start, within these limits (Ipopt's default is 1). The objective is 1 at the start and
#: its gradient a few 1e-3 (most of the load transfer is the corner's, whatever the damping), so
#: multipliers of 1 made the first step the bounds' (4.8e-3 long on full7_knee4's lap, where the
#: second was 0.11). Measured on the full lap: knee4 12 -> 11 iterations, knee6 43 -> 34,
#: asym_knee 17 -> 14, the same optima (L-BFGS: knee4 15 -> 15, knee6 37 -> 32; not switched)
GN_BOUND_MULTIPLIERS = (1e-8, 1.0)
#: what a result says of ``hessian = "gauss-newton"`` (options["hessian_method"])
GAUSS_NEWTON_METHOD = ("Ipopt with the Gauss-Newton Hessian 2 J'J of the residuals' exact Jacobian (one fused "
                       "tangent sweep per iterate) plus NL2SOL's structured secant for their own curvature")

#: the environment variable that caps a compiled sweep's threads (its derivative directions, a
#: Gauss-Newton fit's tangent beside its forward sweep): set to 1 in a batch's worker processes,
#: which already take a core each
SWEEP_THREADS_ENV = "DAMPER_CASADI_SWEEP_THREADS"


#: the C compiler's level of a fit's compiled sweeps on a lap shorter than the problem's
#: ``COMPILE_FROM_STEPS`` (the quick lap's): their solve is shorter than the compile. Measured on
#: the 1 s quick lap from an empty cache (the full car, radau2): the Gauss-Newton sweep of the
#: six-parameter knee fit compiles in 2.9 s at -O0 against 6.1 s at -O2 and solves in 0.59 s
#: against 0.32 s; the grip fit's exact-Hessian sweeps 3.2 s against 10.7 s, solving in 0.96 s
#: against 0.49 s. A full lap's sweeps keep the build cache's level (-O2).
SHORT_LAP_CFLAGS = ("-O0",)


def sweep_cflags(problem) -> tuple:
    """The compiler flags of ``problem``'s compiled lap sweeps: :data:`SHORT_LAP_CFLAGS` on a
    lap of fewer than ``COMPILE_FROM_STEPS`` steps that compiles by its own choice (its Hessian,
    or its file's ``compile = "always"``), else none (the build cache's level). ``compiled =
    True`` keeps the cache's level: the caller asks for the long lap's path, as a multi-start's
    window solves do (they load the whole lap's libraries, compiled before the screen)."""
    short = problem.lap.n - 1 < problem.COMPILE_FROM_STEPS
    return SHORT_LAP_CFLAGS if short and problem.compiled is not True else ()


def sweep_threads(problem) -> int:
    """The problem's ``threads``, at most :data:`SWEEP_THREADS_ENV`'s value where it is set."""
    cap = os.environ.get(SWEEP_THREADS_ENV, "").strip()
    return max(1, min(int(problem.threads), int(cap))) if cap.isdigit() else max(1, int(problem.threads))


def _full_parameters(problem, theta):
    """The model's parameter vector (MX) with the free parameters ``theta`` [SI] in place."""
    dyn = problem.dynamics
    names = list(dyn.param_names)
    pfull = ca.MX(ca.DM(dyn.parameter_vector(problem.base_values())))
    for k, f in enumerate(problem.free):
        pfull[names.index(f.name)] = theta[k]
    return pfull


def _terms(problem, bound, extra_outputs=(), residuals: bool = False) -> ca.Function:
    """``(x, [u; d], p, h) -> [contributions; extra outputs]``: at a step's start the objective
    terms' per-sample contributions and any other outputs (or states, by name) the NLP needs;
    with ``residuals``, then the least-squares terms' residuals (the Gauss-Newton Hessian's)."""
    dyn = problem.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    x, ue, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu + bound.nd), ca.SX.sym("p", npar), ca.SX.sym("h")
    u, d = ue[:nu], ue[nu:]
    c, _ = bound.sample(x, u, d, p)
    y = dyn.outputs(x, u, p)
    states = list(dyn.state_names)
    rows = [y[dyn.output_index(n)] if n in dyn.output_names else x[states.index(n)] for n in extra_outputs]
    if residuals:
        rows.append(bound.residual(x, u, d, p))
    return ca.Function("terms", [x, ue, p, h], [ca.vertcat(c, *rows)], SX_OPTIONS)


def _step_function(problem, bound, extra_outputs=(), residuals: bool = False):
    """One SX step ``(x, [u; d], p, h) -> (next state, [contributions; extra outputs])``: the
    next state, and at the step's start the terms of :func:`_terms`."""
    from damper_casadi.emit.integrators import step_function

    dyn = problem.dynamics
    nu = len(dyn.input_names)
    terms = _terms(problem, bound, extra_outputs, residuals)
    x, ue, p, h = (ca.SX.sym(terms.name_in(i), terms.sparsity_in(i)) for i in range(4))
    advance = step_function(dyn, problem.integrator, problem.newton_iterations, problem.newton_jacobian)
    return ca.Function("step", [x, ue, p, h], [advance(x, ue[:nu], p, h), terms(x, ue, p, h)], SX_OPTIONS)


def _implicit_sweep_step(problem, bound, extra_outputs=(), residuals: bool = False):
    """The :class:`~damper_casadi.compiled.lap_sweep.ImplicitSweepStep` of :func:`_step_function`
    where the problem's derivatives come from the implicit function theorem, else ``None``."""
    if not problem.implicit_derivatives:
        return None
    from damper_casadi.compiled.lap_sweep import ImplicitSweepStep
    from damper_casadi.emit.integrators import implicit_step

    dyn = problem.dynamics
    return ImplicitSweepStep(implicit_step(dyn, problem.integrator, problem.newton_iterations,
                                           problem.newton_jacobian), len(dyn.input_names),
                             _terms(problem, bound, extra_outputs, residuals))


def _implicit_of(problem, bound, extra_outputs=(), residuals: bool = False):
    """What makes :func:`_implicit_sweep_step` (for :func:`~damper_casadi.compiled.lap_sweep.shared_sweep`,
    which calls it only for a sweep it has not made yet), or ``None`` where the problem's
    derivatives are the unrolled step's."""
    if not problem.implicit_derivatives:
        return None
    return lambda: _implicit_sweep_step(problem, bound, extra_outputs, residuals)


def objective_sweep(problem, theta, x0, U, u_last):
    """The objective terms' sums over one sweep of the problem's lap, as CasADi MX
    expressions of the free parameters ``theta`` [SI], the initial state ``x0``, the inputs
    of each step ``U`` (nu x N) and the last input; returns ``(bound objective, sums,
    values)``. (The objective terms' data enter as constants.)"""
    bound = problem.bound_objective()
    pfull = _full_parameters(problem, theta)
    step = _step_function(problem, bound)
    N = U.shape[1]
    D = ca.DM(bound.data)
    Ue = ca.vertcat(U, D[:, :N]) if bound.nd else U
    X, C = step.mapaccum("sweep", N)(x0, Ue, pfull, problem.lap.dt)
    c_last, _ = bound.sample(X[:, -1], u_last, D[:, N] if bound.nd else ca.DM(0, 1), pfull)
    S = ca.sum2(C[: bound.nc, :]) + c_last
    return bound, S, bound.values([S[i] for i in range(bound.nc)], ca)


def _ride(traj) -> dict:
    """ISO 2631-1's a_w and VDV of the optimum's body acceleration (empty when the model has none)."""
    from damper_casadi.analysis.iso2631 import ride_summary

    return ride_summary(traj)


class Transcription:
    """The NLP of a FitProblem, multiple or single shooting (built once, solvable many times)."""

    def __init__(self, problem):
        t0 = time.perf_counter()
        self.problem = problem
        self.dyn = dyn = problem.dynamics
        self.free_names = [f.name for f in problem.free]
        self.free_idx = [list(dyn.param_names).index(n) for n in self.free_names]
        self.p_base = dyn.parameter_vector(problem.base_values())
        self._scaling()
        self._lap_inputs()
        self.bound = bo = problem.bound_objective()
        self.D = bo.data  # nd x (N + 1)
        from damper_casadi.fit import own_constraints

        self.own_names = own_constraints.probe(self, problem.own_constraints)  # rows they read
        step = self._step()
        z = ca.MX.sym("z", len(self.free_names))
        Xs = ca.MX.sym("X", dyn.nx, 0 if self.single else self.K)
        Upar = ca.MX.sym("U", self.nu + bo.nd, self.N)
        x0par = ca.MX.sym("x0", dyn.nx)
        Jpar = ca.MX.sym("J0")
        scales = ca.MX.sym("scales", len(bo.terms))
        pfull = ca.MX(ca.DM(self.p_base))
        for k, i in enumerate(self.free_idx):
            pfull[i] = self.scale[k] * z[k]
        x_final, Y, g, lbg, ubg = self._shooting(step, Xs, Upar, x0par, pfull)
        # the last sample, from the final shooting state and the last input
        ulast = ca.MX.sym("ulast", self.nu + bo.nd)
        c_last, _ = bo.sample(x_final, ulast[: self.nu], ulast[self.nu:], pfull)
        S = ca.sum2(Y[: bo.nc, :]) + c_last
        values = bo.values([S[i] for i in range(bo.nc)], ca)
        J = bo.nlp_objective(values[: len(bo.terms)], [scales[i] for i in range(len(bo.terms))], ca) / Jpar
        self.values_fn = ca.Function("term_values", [z, ca.vec(Xs), Upar, ulast, x0par],
                                     [ca.vertcat(*values)] if values else [ca.MX(0, 1)])
        self._constraints(g, lbg, ubg, values, z, pfull, Y, x0par)
        self.nlp = {
            "x": ca.vertcat(z, ca.vec(Xs)),
            "f": J,
            "g": ca.vertcat(*g) if g else ca.MX(0, 1),
            "p": ca.vertcat(ca.vec(Upar), ulast, x0par, Jpar, scales),
        }
        self.lbg = np.concatenate([np.asarray(a, dtype=float).ravel() for a in lbg] or [np.zeros(0)])
        self.ubg = np.concatenate([np.asarray(a, dtype=float).ravel() for a in ubg] or [np.zeros(0)])
        self.objective_fn = ca.Function("objective", [self.nlp["x"], self.nlp["p"]], [J])
        self.gradient_fn = ca.Function("gradient", [self.nlp["x"], self.nlp["p"]], [ca.gradient(J, self.nlp["x"])])
        self.build_s = time.perf_counter() - t0

    def _scaling(self) -> None:
        """Each free parameter's scale (its start's size), and the scaled start and bounds."""
        free = self.problem.free
        start = np.array([self.problem.start_value(f) for f in free])
        fallback = np.array([max(abs(f.upper) if math.isfinite(f.upper) else 1.0, 1.0) * 0.1 for f in free])
        # a start far below its bounds' size (1e-30) would scale its variable so that no step
        # Ipopt takes moves it: the scale is at least 1e-6 of the bounds' size
        floor = np.array([1e-6 * max(abs(f.lower) if math.isfinite(f.lower) else 0.0,
                                     abs(f.upper) if math.isfinite(f.upper) else 0.0, 1e-300) for f in free])
        self.scale = np.where(np.abs(start) > 0, np.maximum(np.abs(start), floor), fallback)
        self.z0 = start / self.scale
        self.lbz = np.array([f.lower for f in free]) / self.scale
        self.ubz = np.array([f.upper for f in free]) / self.scale

    def _lap_inputs(self) -> None:
        """The lap cut into K shooting intervals of M steps, and each step's inputs."""
        from damper_casadi.simulate import drive_inputs

        problem, lap = self.problem, self.problem.lap
        self.single = problem.transcription == "single_shooting"
        M = problem.steps_per_interval
        K = (lap.n - 1) // M
        self.M, self.K, self.N = M, K, K * M
        Uall = drive_inputs(problem.model, lap, problem.roads, problem.inputs)
        self.U = Uall[: self.N]  # N x nu (inputs of each step)
        self.u_last = Uall[self.N]
        self.h = lap.dt
        self.nx, self.nu = self.dyn.nx, len(self.dyn.input_names)

    def _step(self):
        """One SX step (the next state, the objective terms' contributions and the travel
        outputs), and the whole lap as one compiled C call where that can be done."""
        problem, bo = self.problem, self.bound
        self.travel_names = []
        if problem.wheel_travel is not None:
            from damper_casadi.symbolic import Spring

            self.travel_names = [f"{e.name}.deflection" for e in problem.model.topology.elements
                                 if isinstance(e, Spring)]
        #: every per-sample row the NLP reads beside the objective: travel's, then own constraints'
        self.row_names = list(dict.fromkeys(self.travel_names + self.own_names))
        self.compile_error = None
        self.sweep = self.travel = None
        mode = problem.compile_mode()
        self.hessian_fallback = None
        if problem.hessian == "gauss-newton":
            why = self._gauss_newton_refusal(mode)
            if why is None:
                self._gauss_newton_sweep()
                self.compiled = True
                return None  # the whole lap is the compiled sweep
            # a fit made from a Gauss-Newton problem (another objective, its own constraints,
            # multiple shooting, the virtual machine) that the Gauss-Newton Hessian cannot serve
            # is solved with L-BFGS, and its result says so and why
            self.hessian_fallback = f"hessian = \"gauss-newton\" cannot be used: {why}; solved with \"limited-memory\""
            self.problem = problem = dataclasses.replace(problem, hessian="limited-memory")
        step = _step_function(problem, bo, self.row_names)
        # the whole lap and its derivatives as one C call each (compiled/lap_sweep.py) in single
        # shooting: tangent sweeps for per-sample constraints, second order for the exact
        # Hessian (both together keep CasADi's graph over the compiled step)
        exact = problem.hessian == "exact"
        if mode is not False and self.single and not (self.row_names and exact):
            self._compiled_sweep(step, exact, mode)
        if mode is not False and self.sweep is None and self.compile_error is None:
            from damper_casadi.compiled.build import maybe_compiled

            step, self.compile_error = maybe_compiled(step, required=mode is True, derivatives=2 if exact else 1)
        self.compiled = mode is not False and self.compile_error is None
        return step

    def _compiled_sweep(self, step, exact: bool, mode) -> None:
        """The lap's sweep as compiled C (``self.sweep``; with wheel travel, ``self.travel``);
        a compile that fails is kept as ``compile_error`` unless compiling was required."""
        from damper_casadi.compiled.lap_sweep import StoredOutputs, SweepCallback, shared_sweep
        from damper_casadi.errors import CodegenError

        problem, bo = self.problem, self.bound
        try:
            travel = bool(self.row_names)  # per-sample outputs: kept, Jacobian by tangent sweeps
            name = "dc_sweep2" if exact else "dc_sweep_t" if travel else "dc_sweep"
            implicit = _implicit_of(problem, bo, self.row_names)
            if implicit is not None:
                name += "_ift"
            sweep = shared_sweep(step, name, implicit, second_order=exact, tangent=travel,
                                 cflags=sweep_cflags(problem))
            self.sweep = SweepCallback(sweep, self.inputs_with_data()[0], self.h, store=travel, threads=sweep_threads(problem))
            if travel:
                self.travel = StoredOutputs(self.sweep, range(bo.nc, bo.nc + len(self.row_names)))
        except CodegenError as e:
            if mode is True:
                raise
            self.compile_error = str(e)

    def _gauss_newton_refusal(self, mode) -> str | None:
        """Why the Gauss-Newton Hessian cannot serve this problem (``None``: it can)."""
        from damper_casadi.compiled.build import have_compiler

        problem, bo = self.problem, self.bound
        if not bo.gauss_newton:
            return ("every objective term (and every term a constraint bounds) must be a sum of squares to minimise "
                    f"({', '.join(b.label for b in bo.all if not b.sum_of_squares)} is not)")
        if not self.single:
            return "it needs transcription = \"single_shooting\""
        if self.row_names:
            return "per-sample constraints (wheel travel, own constraints on outputs) need hessian = \"exact\" or " \
                "\"limited-memory\""
        if mode is False and (problem.compiled is False or not have_compiler()):
            return "it runs the lap as a compiled sweep (compiled = false, or no C compiler was found)"
        return None

    def _gauss_newton_sweep(self) -> None:
        """The lap as a :class:`~damper_casadi.compiled.lap_sweep.GaussNewtonSweep`
        (``hessian = "gauss-newton"``): the steps' outputs are the terms' contributions and
        then their residuals, the derivatives one fused tangent sweep per point."""
        from damper_casadi.compiled.lap_sweep import GaussNewtonSweep, shared_sweep

        problem, bo = self.problem, self.bound
        n = len(self.free_idx)
        step = _step_function(problem, bo, residuals=True)
        implicit = _implicit_of(problem, bo, residuals=True)
        name = f"dc_sweep_gn{n}" + ("_ift" if implicit is not None else "")
        sweep = shared_sweep(step, name, implicit, adjoint=False, directions=n, seed_rows=tuple(self.free_idx),
                             cflags=sweep_cflags(problem))
        offsets = np.cumsum([bo.nc] + bo.residual_sizes)
        rows = [list(range(offsets[t], offsets[t + 1])) for t in range(bo.nc)]
        self.sweep = GaussNewtonSweep(sweep, self.inputs_with_data()[0], self.h, self.free_idx, rows,
                                      threads=sweep_threads(problem))

    def _shooting(self, step, Xs, Upar, x0par, pfull):
        """The lap's states and contributions: ``(x_final, Y, g, lbg, ubg)``, with the
        continuity constraints of multiple shooting."""
        nx, M, K = self.dyn.nx, self.M, self.K
        if self.sweep is not None:
            S_steps, x_final = self.sweep(pfull, x0par)
            return x_final, S_steps, [], [], []  # the sums over the steps (one column)
        if self.single:
            Xall, Y = step.mapaccum("sweep", self.N)(x0par, Upar, pfull, self.h)
            return Xall[:, self.N - 1], Y, [], [], []
        # M steps composed inside an interval, the K intervals mapped over two threads
        xm, um = ca.MX.sym("x", nx), ca.MX.sym("u", self.nu + self.bound.nd, M)
        pm, hm = ca.MX.sym("p", len(self.p_base)), ca.MX.sym("h")
        Xa, Ya = step.mapaccum("interval_steps", M)(xm, um, pm, hm)
        interval = ca.Function("interval", [xm, um, pm, hm], [Xa[:, -1], Ya])
        starts = ca.horzcat(x0par, Xs[:, : K - 1])
        Xend, Y = interval.map(K, "thread", 2)(starts, Upar, pfull, self.h)
        return Xs[:, K - 1], Y, [ca.vec(Xend - Xs)], [np.zeros(nx * K)], [np.zeros(nx * K)]

    def _constraints(self, g, lbg, ubg, values, z, pfull, Y, x0par) -> None:
        """Append the epsilon constraints on terms, ``c2 <= c1``, the damper-curve constraints
        and the wheel-travel limit to ``g`` (with their bounds)."""
        problem, bo = self.problem, self.bound
        for k, (term, lo, hi) in enumerate(problem.term_bounds):  # epsilon constraints
            if lo is None and hi is None:
                continue  # evaluated and reported only
            g.append(values[len(bo.terms) + k])
            lbg.append([-np.inf if lo is None else float(lo)])
            ubg.append([np.inf if hi is None else float(hi)])
        if problem.c2_le_c1:
            names = list(self.dyn.param_names)

            def value(n):  # a free parameter's scaled variable, or a fixed value
                if n in self.free_names:
                    k = self.free_names.index(n)
                    return self.scale[k] * z[k]
                return self.p_base[names.index(n)]

            for lo, hi in problem.ordered_pairs():
                g.append(value(lo) - value(hi))
                lbg.append([-np.inf])
                ubg.append([0.0])
        dc = problem.damper_constraints
        if dc is not None and dc.active:
            for gexpr, lo, hi, _what in dc.expressions(problem.model, pfull):
                g.append(gexpr)
                lbg.append(np.full(gexpr.numel(), lo))
                ubg.append(np.full(gexpr.numel(), hi))
        rows = None
        if self.row_names:
            R = self.travel(pfull, x0par) if self.travel is not None else Y[bo.nc:, :]
            rows = {n: R[k, :] for k, n in enumerate(self.row_names)}
        if self.travel_names:
            self._travel_constraint(g, lbg, ubg, rows)
        from damper_casadi.fit import own_constraints

        self.own_rows = own_constraints.append(self, problem.own_constraints, pfull, rows or {}, g, lbg, ubg)

    def _travel_constraint(self, g, lbg, ubg, rows) -> None:
        """Every spring's deflection from its static value within the wheel-travel limit, at
        every step."""
        from damper_casadi.simulate import initial_state

        problem, dyn = self.problem, self.dyn
        xs0 = dyn.augment(initial_state(problem.model, problem.start_values()))
        y0 = np.array(dyn.outputs(xs0, np.zeros(self.nu), self.p_base)).ravel()
        stat = np.array([y0[dyn.output_index(nm)] for nm in self.travel_names])
        T = ca.vertcat(*[rows[n] for n in self.travel_names]) - ca.repmat(ca.DM(stat), 1, self.N)
        g.append(ca.vec(T))
        lim = float(problem.wheel_travel)
        lbg.append(-lim * np.ones(len(stat) * self.N))
        ubg.append(lim * np.ones(len(stat) * self.N))

    # --- helpers --------------------------------------------------------------------------

    def values_of(self, z) -> dict:
        vals = dict(self.problem.base_values())
        for k, n in enumerate(self.free_names):
            vals[n] = float(self.scale[k] * z[k])
        return vals

    def initial_guess(self, z, x0):
        """Shooting states from a simulation at ``z``."""
        from damper_casadi.emit.integrators import step_function

        p = self.p_base.copy()
        p[self.free_idx] = self.scale * np.asarray(z)
        step = step_function(self.dyn, self.problem.integrator, self.problem.newton_iterations,
                             self.problem.newton_jacobian)
        sim = np.array(step.mapaccum(self.N)(x0, self.U.T, p, self.h))
        return sim[:, self.M - 1 :: self.M]

    def inputs_with_data(self) -> tuple[np.ndarray, np.ndarray]:
        """(nu + nd) x N inputs of the steps with the objective data, and the last sample's."""
        Ue = np.vstack([self.U.T, self.D[:, : self.N]])
        return Ue, np.concatenate([self.u_last, self.D[:, self.N]])

    def parameters(self, x0, J0, scales=None) -> np.ndarray:
        Ue, ul = self.inputs_with_data()
        scales = self.problem.start_scales()[: len(self.bound.terms)] if scales is None else scales
        return np.concatenate([Ue.ravel(order="F"), ul, x0, [J0], np.asarray(scales, dtype=float)])

    # --- solve ------------------------------------------------------------------------------

    def solve(self, progress=None, raise_on_failure=False) -> FitResult:
        """Solve the NLP with Ipopt from the problem's start: a :class:`FitResult` (a failure
        is one, with Ipopt's status and the last iterate; ``raise_on_failure`` raises it)."""
        prob = self.problem
        t_start = time.perf_counter()
        if hasattr(self.sweep, "reset"):
            self.sweep.reset()  # a Gauss-Newton sweep's secant history is this solve's own
        if self.hessian_fallback and progress is not None:
            progress(f"problem '{prob.name}': {self.hessian_fallback}")
        start = self._start()
        opts = self._ipopt_options(progress, start)
        t1 = time.perf_counter()
        res, st = self._ipopt(opts, start)
        t2 = time.perf_counter()
        status = st.get("return_status", "unknown")
        w = np.array(res["x"]).ravel()
        vals = self.values_of(w[: len(self.free_names)])
        finite = bool(np.all(np.isfinite(w)))
        if not finite or status == "Invalid_Number_Detected":
            status = "Invalid_Number_Detected"
        whole = prob.report is True  # (REPORT_CHECKED: the optimum checked, the start not simulated)
        if prob.report:
            if whole:
                self._start_simulated(start)
            traj, final_terms, success, status, step_check = self._judged(vals, finite, status, start.terms)
        else:  # the optimum only: its terms from the NLP's own sweep
            traj, step_check, success = None, {}, status == "Solve_Succeeded"
            final_terms = self._own_terms(w, start) if finite else {k: float("nan") for k in start.terms}
        nt = len(self.bound.terms)
        ms_value = None
        if nt == 1 and self.bound.terms[0].least_squares:  # the NLP's own value (multiple shooting: at its states)
            ms_value = math.sqrt(max(float(res["f"]), 0.0) * start.J0)
        lam_z = np.array(res["lam_x"]).ravel()[: len(self.free_names)]
        result = FitResult(
            problem=prob.name,
            model=prob.model.name,
            success=success,
            status=status,
            iterations=int(st.get("iter_count", 0)),
            wall_s=time.perf_counter() - t_start + self.build_s,
            params={n: vals[n] for n in self.free_names},
            initial_params={f.name: prob.start_value(f) for f in prob.free},
            objective=self.bound.reported(list(final_terms.values())[:nt], start.scales),
            initial_objective=self.bound.reported(start.v0, start.scales),
            fixed={k: v for k, v in prob.base_values().items() if k not in self.free_names},
            trajectory=traj,
            initial_trajectory=start.trajectory,
            multiple_shooting_objective=ms_value,
            timings={"build": self.build_s, "setup": t1 - t_start, "ipopt": t2 - t1,
                     "per_iteration": (t2 - t1) / max(int(st.get("iter_count", 0)), 1),
                     # inside Ipopt: the time in each of the NLP's functions, the rest is Ipopt's own
                     **{k[7:]: float(v) for k, v in st.items() if k.startswith("t_wall_nlp_")},
                     "post": time.perf_counter() - t2},
            calls={k[7:]: int(v) for k, v in st.items() if k.startswith("n_call_nlp_")},
            options=self._options(),
            kinds={f.name: prob.model.kind(f.name) for f in prob.free},
            objective_output=self.bound.label,
            objective_unit=self.bound.unit,
            objective_sense=self.bound.sense,
            terms=final_terms,
            initial_terms=start.terms,
            term_units={b.label: b.unit for b in self.bound.all},
            term_signals=self._signals(self.bound, traj, start.trajectory, vals) if whole else {},
            dampers=law_descriptions(prob.model, {**prob.base_values(), **vals} if finite else None),
            provenance=prob.provenance(),
            bounds={f.name: (f.lower, f.upper) for f in prob.free},
            step_check=step_check,
            modes=self._modes(vals) if finite and whole else {},
            bound_multipliers={n: float(lam_z[k]) for k, n in enumerate(self.free_names)},
            spec=prob.spec_record(),
            environment=environment(),
            lap_csv=embedded_lap(prob.spec),
            stops=stop_times(traj),
            ride=_ride(traj) if finite and traj is not None else {},
            constraints=self._own_summary(res),
        )
        if not success and raise_on_failure:
            raise SolveError(f"problem '{prob.name}': {result.failure_reason}; last iterate {result.params}", result)
        return result

    def _start(self):
        """The start, simulated once: its state, trajectory, term values, their scales, the
        objective's normalisation ``J0`` and the NLP's starting point and bounds.

        Raises
        ------
        DamperCasadiError
            The objective is not finite at the start."""
        from types import SimpleNamespace

        prob, bo = self.problem, self.bound
        nt = len(bo.terms)
        x0 = prob.start_state()
        if self.single and self.sweep is not None:
            # the compiled sweep's forward at the start, which Ipopt's first evaluation then
            # reuses: its sums scale the NLP; the start's trajectory with every output, and the
            # terms a result reports from it (as it reports the optimum's), come after the solve
            # (_start_simulated)
            traj = None
            Ue, ul = self.inputs_with_data()
            v = np.array(self.values_fn(self.z0, np.zeros(0), Ue, ul, x0)).ravel()
            terms = {b.label: float(x) for b, x in zip(bo.all, v)}
        else:
            traj = prob.simulate()
            terms = prob.term_values(trajectory=traj)
        scales = prob.start_scales(terms)[:nt]
        v0 = list(terms.values())[:nt]
        if not all(np.isfinite(v0)):
            raise DamperCasadiError(f"problem '{prob.name}': the objective is not finite at the start values "
                                    f"({', '.join(f'{k} = {v}' for k, v in terms.items())})")
        J0 = max(abs(float(bo.nlp_objective(v0, scales, np))), 1e-12)
        nX = 0 if self.single else self.nx * self.K
        X0 = np.zeros((self.nx, 0)) if self.single else self.initial_guess(self.z0, x0)
        return SimpleNamespace(x0=x0, trajectory=traj, terms=terms, scales=scales, v0=v0, J0=J0,
                               w0=np.concatenate([self.z0, X0.T.ravel()]),
                               lbx=np.concatenate([self.lbz, -np.inf * np.ones(nX)]),
                               ubx=np.concatenate([self.ubz, np.inf * np.ones(nX)]))

    def _own_terms(self, w, start) -> dict:
        """Every term's value at the NLP's point ``w`` by its own sweep (or shooting), as
        :meth:`_start` takes the start's (a result of ``report = False``)."""
        Ue, ul = self.inputs_with_data()
        nz = len(self.free_names)
        v = np.array(self.values_fn(w[:nz], w[nz:], Ue, ul, start.x0)).ravel()
        return {b.label: float(x) for b, x in zip(self.bound.all, v)}

    def _start_simulated(self, start) -> None:
        """The start's trajectory with every output and its terms by plain simulation, where
        :meth:`_start` took them from the NLP's own sweep (the result reports these)."""
        if start.trajectory is None:
            prob = self.problem
            start.trajectory = prob.simulate()
            start.terms = prob.term_values(trajectory=start.trajectory)
            start.v0 = list(start.terms.values())[: len(self.bound.terms)]

    def _gradient_scale(self, start) -> float:
        """The objective's largest gradient component at the start, within
        :data:`GN_BOUND_MULTIPLIERS` (the NLP's own gradient: a Gauss-Newton sweep's tangent at
        the start, which Ipopt's first gradient then reuses)."""
        g = np.array(self.gradient_fn(start.w0, self.parameters(start.x0, start.J0, start.scales))).ravel()
        lo, hi = GN_BOUND_MULTIPLIERS
        top = float(np.max(np.abs(g))) if g.size else hi
        return float(min(max(top, lo), hi)) if math.isfinite(top) else hi

    def _ipopt_options(self, progress, start) -> dict:
        """Ipopt's options for this problem (and the progress reporter)."""
        prob = self.problem
        opts: dict = {
            "ipopt": {
                "print_level": 0,
                "max_iter": prob.max_iter,
                "tol": prob.tol,
                # Gauss-Newton: Ipopt's "exact" Hessian, which the sweep's callback makes J'J
                "hessian_approximation": "exact" if prob.hessian == "gauss-newton" else prob.hessian,
                # L-BFGS keeps 20 pairs, not Ipopt's 6: the same iterations with half the line
                # search's trial points (full7_knee6 on the full lap: 181 objective sweeps in
                # 36 iterations, 23.8 s, against 10.6 s in 35)
                **({"limited_memory_max_history": LBFGS_HISTORY} if prob.hessian == "limited-memory" else {}),
                "honor_original_bounds": "yes",
                "sb": "yes",
                # Gauss-Newton: the barrier parameter chosen adaptively (12 iterations on
                # full7_knee4's lap against 18 with the monotone default; L-BFGS takes 15),
                # and a line search of at most GN_LINE_SEARCH_STEPS cuts: the exact gradient asks
                # for decreases below the objective's noise (the implicit steps' stage tolerance)
                # near the optimum, where Ipopt's filter otherwise halved the step 978 times
                **({"mu_strategy": "adaptive", "accept_after_max_steps": GN_LINE_SEARCH_STEPS}
                   if prob.hessian == "gauss-newton" else {}),
                **({"bound_mult_init_val": self._gradient_scale(start)} if prob.hessian == "gauss-newton" else {}),
                **dict(prob.ipopt_options),
            },
            "print_time": False,
            # the sweep's Gauss-Newton derivatives are along the free parameters only: no
            # multipliers of the NLP's parameters (nothing reads them)
            **({"calc_lam_p": False} if prob.hessian == "gauss-newton" else {}),
        }
        if progress is not None:
            opts["iteration_callback"] = _IterationReporter(
                "progress", self.nlp["x"].numel(), self.nlp["g"].numel(), self.nlp["p"].numel(), progress, []
            )
        return opts

    def _own_summary(self, res) -> dict:
        """The own constraints at Ipopt's last iterate (:func:`own_constraints.summary`)."""
        if not self.own_rows:
            return {}
        from damper_casadi.fit import own_constraints

        return own_constraints.summary(self.own_rows, res["g"], res["lam_g"], self.lbg, self.ubg)

    def _ipopt(self, opts: dict, start):
        """One Ipopt solve: its result and statistics (a Ctrl-C stops the command here)."""
        import re

        from damper_casadi import interrupt

        prob = self.problem
        # CasADi's names: a letter, then letters, digits and single underscores
        solver = ca.nlpsol("fit_" + (re.sub(r"[^A-Za-z0-9]+", "_", prob.name).strip("_") or "problem"), "ipopt",
                           self.nlp, opts)
        pval = self.parameters(start.x0, start.J0, start.scales)
        res = None
        try:
            res = solver(x0=start.w0, lbx=start.lbx, ubx=start.ubx, lbg=self.lbg, ubg=self.ubg, p=pval)
        except KeyboardInterrupt:
            interrupt.request()
        # Ctrl-C: CasADi turns it into a failed solve (NonIpopt_Exception_Thrown); the command stops
        interrupt.check(f"the solve of problem '{prob.name}'")
        return res, solver.stats()

    def _judged(self, vals: dict, finite: bool, status: str, init_terms: dict):
        """The optimum simulated on the converged step and its step checked:
        ``(trajectory, terms, success, status, step_check)``."""
        prob = self.problem
        traj, sim_error = None, None
        try:
            traj = prob.simulate(vals) if finite else None
        except DamperCasadiError as e:
            traj, sim_error = None, str(e)
        final_terms = prob.term_values(vals, trajectory=traj) if traj is not None else \
            {k: float("nan") for k in init_terms}
        success = status == "Solve_Succeeded"
        step_check = self._step_check(vals, traj, final_terms, init_terms) if traj is not None else {}
        if success and sim_error is not None:
            # the optimum of the NLP's step, but the converged simulation of it fails (blows up,
            # or its Newton iterations do not converge): not a result
            success, status = False, "Simulation_Failed"
            step_check = {"pass": False, "error": sim_error}
        elif success and step_check and not step_check["pass"]:
            success, status = False, ("Step_Not_Accurate" if step_check.get("halving_pass") is False and
                                      step_check.get("own_step_pass", True) else "Step_Not_Converged")
        return traj, final_terms, success, status, step_check

    def _options(self) -> dict:
        """What the result records of how it was solved."""
        prob = self.problem
        gn = {"hessian_method": GAUSS_NEWTON_METHOD} if prob.hessian == "gauss-newton" else {}
        level = {True: {}, False: {"report": "the optimum only"},
                 REPORT_CHECKED: {"report": "the optimum and its step check (the start not simulated)"}}
        return {"hessian": prob.hessian, **gn, **level[prob.report],
                **({"hessian_fallback": self.hessian_fallback} if self.hessian_fallback else {}),
                "transcription": prob.transcription, "compiled": bool(self.compiled),
                **({"compile_error": self.compile_error} if self.compile_error else {}),
                "steps_per_interval": self.M, "intervals": self.K,
                "dt": self.h, "samples": self.N + 1, "integrator": prob.integrator,
                "newton_iterations": prob.newton_iterations, "newton_jacobian": prob.newton_jacobian,
                "step_derivatives": prob.step_derivatives,
                "initial_state": prob.initial_state,
                "settle_s": prob.settle}

    def _modes(self, vals) -> dict:
        """The optimum's modes with their damping ratios (low- and high-speed slopes), or why
        there are none."""
        from damper_casadi.analysis.modes import modal_damping

        try:
            return modal_damping(self.problem.model, vals)
        except DamperCasadiError as e:
            return {"error": str(e)}

    def _step_check(self, vals, traj, final_terms, init_terms=None) -> dict:
        """The step at the optimum: :meth:`_own_step_check` (an implicit step's Newton
        iterations), then the optimum simulated again at h/2: its objective terms within
        :data:`~damper_casadi.fit.result.STEP_HALVING_RTOL` of the reported ones
        (``halving_rel_diff``; past it the fit is a failure, ``Step_Not_Accurate``: the
        optimum is partly the step's error)."""
        from damper_casadi.fit.result import STEP_HALVING_FAIL_RTOL, STEP_HALVING_RTOL

        out = self._own_step_check(vals, traj, final_terms, init_terms)
        if out and not out.get("pass", True):
            return {**out, "own_step_pass": False}
        if out:
            out["own_step_pass"] = True
        prob = self.problem
        try:
            half = prob.term_values(vals, trajectory=prob.simulate_halved(vals))
        except DamperCasadiError as e:
            return {**out, "pass": False, "halving_pass": False, "error": f"the optimum at h/2 fails: {e}"}
        diffs = term_differences(half, final_terms, init_terms)
        worst = max(diffs, key=diffs.get) if diffs else None
        rel = float(diffs[worst]) if worst is not None else 0.0
        ok = bool(rel <= STEP_HALVING_FAIL_RTOL)
        out.update(halving_rel_diff=rel, halving_term=worst, halving_rtol=STEP_HALVING_RTOL,
                   halving_fail_rtol=STEP_HALVING_FAIL_RTOL, halving_pass=ok, halved_terms=dict(half))
        out["pass"] = bool(out.get("pass", True) and ok)
        dt = f"{prob.lap.dt * 1000:.3g} ms"
        if not ok:
            out["message"] = (f"the optimum's {worst} at h = {dt} and at h/2 differ by {rel:.2g} (allowed "
                              f"{STEP_HALVING_FAIL_RTOL:g}): the optimum is mostly the step's error; fit with a "
                              f"shorter dt, or narrower damping bounds")
        elif rel > STEP_HALVING_RTOL:
            out["warning"] = (f"the optimum's {worst} at h = {dt} and at h/2 differ by {rel:.2g} (above "
                              f"{STEP_HALVING_RTOL:g}): the value carries the step's error, and the optimum may "
                              f"too; fit on the full lap with a shorter dt ([lap] dt) to confirm")
        return out

    def _own_step_check(self, vals, traj, final_terms, init_terms=None) -> dict:
        """An implicit step's Newton iterations at the optimum: the NLP's own step (its
        ``newton_iterations`` with ``newton_jacobian``) against the converged step (full Newton,
        the trajectory and terms reported): their stage residuals and how far the objective terms
        of the two are apart. Past :data:`STEP_CONVERGED_RTOL` the NLP optimised a step that does
        not solve its own equations (a knee damper with c2 far from c1 crossing its knee inside a
        step), and its optimum is not a result."""
        from damper_casadi.emit.integrators import IMPLICIT

        prob = self.problem
        if prob.integrator not in IMPLICIT:
            return {}
        out = {"newton_jacobian": prob.newton_jacobian, "newton_iterations": prob.newton_iterations,
               "step_derivatives": prob.step_derivatives,
               "converged_stage_residual": traj.stage_residual, "rtol": STEP_CONVERGED_RTOL}
        if self.sweep is not None and self.sweep.sweep.implicit:
            # the compiled sweep iterates every step to STAGE_TOL: how far it got at the optimum
            from damper_casadi.compiled.lap_sweep import STAGE_TOL

            pv = self.dyn.parameter_vector({**prob.base_values(), **vals})
            self.sweep.states(pv, prob.start_state())
            info = dict(self.sweep.last_stage_info or {})
            ok = info.get("unconverged_steps", 1) == 0
            out.update(stage_residual=info.get("max_residual"), stage_residual_t_s=None, objective_rel_diff=0.0,
                       term=None, sweep_stages=info, stage_tol=STAGE_TOL)
            out["pass"] = bool(ok)
            if not ok:
                out["message"] = (
                    f"the {prob.integrator} step's Newton iterations leave {info.get('unconverged_steps')} step(s) "
                    f"of the lap above the stage residual {STAGE_TOL:g} at the optimum (largest "
                    f"{info.get('max_residual', float('nan')):.2g}): the derivatives are not the step's; use a "
                    f"shorter dt or narrower damping bounds")
            return out
        if prob.newton_jacobian == "full" and not prob.implicit_derivatives:  # the NLP's step is the converged one (as many or more iterations)
            return {**out, "stage_residual": traj.stage_residual, "stage_residual_t_s": traj.stage_residual_t,
                    "objective_rel_diff": 0.0, "term": None, "pass": True}
        try:
            own = prob.simulate(vals, own_step=True, check=False)
            own_terms = prob.term_values(vals, trajectory=own)
        except DamperCasadiError as e:
            return {**out, "pass": False, "error": f"the NLP's own step fails at the optimum: {e}"}
        from damper_casadi.compiled.lap_sweep import STAGE_TOL

        diffs = term_differences(own_terms, final_terms, init_terms)
        worst = max(diffs, key=diffs.get) if diffs else None
        rel = float(diffs.get(worst, 0.0)) if worst is not None else 0.0
        out.update(stage_residual=own.stage_residual, stage_residual_t_s=own.stage_residual_t,
                   objective_rel_diff=rel, term=worst, own_terms=dict(own_terms))
        # a step whose own iterations converged is the converged step, whatever an objective near
        # zero makes of the last bits (a flat road's body acceleration)
        out["pass"] = bool(rel <= STEP_CONVERGED_RTOL or own.stage_residual <= STAGE_TOL)
        if not out["pass"]:
            out["message"] = (
                f"the {prob.integrator} step's {prob.newton_iterations} Newton iterations with the Jacobian at the "
                f"step's start do not converge at the optimum (stage residual {own.stage_residual:.2g} at t = "
                f"{own.stage_residual_t:.3f} s): the NLP's {worst} is {rel:.2g} away from the converged step's "
                f"(allowed {STEP_CONVERGED_RTOL:g}); solve with newton_jacobian = \"full\" in [solver] (full Newton; "
                f"larger lap functions), narrower damping bounds or a shorter dt")
        return out


    def _signals(self, bo, traj, init_traj, vals) -> dict:
        """Each term's per-sample signal, initial and optimal (for the plots)."""
        prob = self.problem
        out = {}
        p1 = self.dyn.parameter_vector(vals)
        p0 = self.dyn.parameter_vector(prob.start_values())
        s0 = bo.signals(init_traj.x, init_traj.u, p0)
        s1 = bo.signals(traj.x, traj.u, p1) if traj is not None else None
        for i, b in enumerate(bo.all):
            out[b.label] = {"label": b.signal_label, "unit": b.signal_unit, "initial": s0[i],
                            "optimal": None if s1 is None else s1[i]}
        return out


#: a term whose value at the optimum is below this fraction of its start's is compared in absolute
#: terms, against this fraction of its start (an objective driven near zero: its relative
#: difference between two steps is the last bits of the arithmetic)
NEAR_ZERO_FRACTION = 1e-2


def term_differences(other: dict, reported: dict, start: dict | None = None) -> dict:
    """Each term's distance between ``other`` and ``reported`` values, relative to the reported
    value, or to :data:`NEAR_ZERO_FRACTION` of its ``start`` value where that is larger."""
    start = start or {}
    out = {}
    for k, v in reported.items():
        ref = max(abs(v), NEAR_ZERO_FRACTION * abs(start.get(k, 0.0)) if math.isfinite(start.get(k, 0.0)) else 0.0,
                  1e-300)
        out[k] = abs(other[k] - v) / ref
    return out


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
        from damper_casadi import interrupt

        if interrupt.requested():
            return [1]  # Ipopt stops at this iteration (User_Requested_Stop); the caller raises
        f = float(arg[1]) if len(arg) > 1 else float("nan")
        self.store.append(f)
        self.report(f"iteration {len(self.store):3d}: objective {f:.6g} (scaled)")
        return [0]

