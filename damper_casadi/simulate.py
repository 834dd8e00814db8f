"""Simulation of a model over a lap and road, from static equilibrium.

The fixed steps the fits use (``rk4``, and the implicit ``radau2`` and ``sdirk2``; compiled where
a compiler is present) and CVODES (the accuracy reference).

The input is held constant over each step (zero-order hold of the lap's samples).
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass
from typing import Mapping

import casadi as ca
import numpy as np

from damper_casadi.errors import AnalysisError, InputDataError
from damper_casadi.inputs.lap import Lap
from damper_casadi.inputs.roads import WheelRoads


@dataclass(frozen=True)
class Trajectory:
    """States and outputs at every sample of a lap.

    Attributes
    ----------
    t : array (N,)
        Time [s].
    x : array (N, nx)
        States ``[q; qd]``.
    y : array (N, ny)
        Outputs in ``output_names`` order.
    u : array (N, nu)
    stage_residual : float
        An implicit step's largest stage residual over the lap [state units] (0 for rk4 and
        CVODES), and ``stage_residual_t`` the time [s] of the step where it occurs.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    state_names: tuple
    output_names: tuple
    input_names: tuple
    method: str
    coordinate_roles: tuple = ()  # each coordinate's role (heave, roll, pitch, wheel, other)
    coordinate_kinds: tuple = ()  # each coordinate's kind (translation, rotation)
    stage_residual: float = 0.0
    stage_residual_t: float = float("nan")
    output_units: tuple = ()  # each output's unit (N, m, m/s, ...), in output_names order
    input_units: tuple = ()  # each input's unit

    def __repr__(self) -> str:
        t = np.asarray(self.t)
        span = f"{t[0]:g}..{t[-1]:g} s" if t.size else "empty"
        return (f"Trajectory({len(t)} samples, {span}, {self.method}, states={list(self.state_names)}, "
                f"{len(self.output_names)} outputs)")

    def state_units(self) -> list[str]:
        """Each state's unit: a coordinate's (m, or rad for a rotation) and its rate's.

        A signal filter's coordinates (after the model's: :mod:`damper_casadi.emit.filtered`)
        are in m/s and their rates in m/s^2."""
        half = len(self.state_names) // 2
        kinds = list(self.coordinate_kinds) or ["translation"] * half
        pos = ["rad" if k == "rotation" else "m" for k in kinds] + ["m/s"] * (half - len(kinds))
        return pos + ["m/s^2" if u == "m/s" else f"{u}/s" for u in pos]

    def columns(self, output_units=None, input_units=None) -> tuple[list[str], np.ndarray]:
        """Column names with units, and the data, of the trajectory.

        Column names with their units (``t [s]``, every state, output and input:
        ``zlf [m]``, ``dW [N]``, ``input.ay [m/s^2]``) and the (samples x columns) data, as
        :meth:`to_csv` and :meth:`to_dataframe` write them.

        Parameters
        ----------
        output_units, input_units : sequence of str, optional
            Each output's and input's unit (default: the ones the simulation recorded).
        """
        def filled(given, own, n):  # given units first; a signal filter's outputs past the model's keep their own
            out = list(given) if given is not None else list(own or [])
            rest = list(own or [])[len(out):]
            return (out + rest + [""] * n)[:n]

        ou = filled(output_units, self.output_units, len(self.output_names))
        iu = filled(input_units, self.input_units, len(self.input_names))

        def col(n, u):
            return f"{n} [{u}]" if u else n

        head = (["t [s]"] + [col(n, u) for n, u in zip(self.state_names, self.state_units())]
                + [col(n, u) for n, u in zip(self.output_names, ou)]
                + [col(f"input.{n}", u) for n, u in zip(self.input_names, iu)])
        data = np.column_stack([np.asarray(self.t)[:, None], self.x, self.y, self.u])
        return head, data

    def to_csv(self, path, output_units=None, input_units=None) -> None:
        """The trajectory as CSV (:meth:`columns`), written atomically.

        Parameters
        ----------
        path : str or Path
            The CSV file to write.
        output_units, input_units : sequence of str, optional
            As :meth:`columns`.
        """
        from damper_casadi.inputs.lap import write_atomic

        head, data = self.columns(output_units, input_units)
        lines = [",".join(head)] + [",".join(repr(float(v)) for v in row) for row in data]
        write_atomic(path, "\n".join(lines) + "\n")

    def to_dataframe(self, output_units=None, input_units=None):
        """The trajectory as a pandas DataFrame.

        The trajectory as a pandas DataFrame indexed by ``t [s]``, one column per state,
        output and input with its unit in the name (:meth:`columns`); the integrator in
        ``attrs``. Needs pandas (``pip install damper-casadi[tables]``).

        Parameters
        ----------
        output_units, input_units : sequence of str, optional
            As :meth:`columns`.
        """
        from damper_casadi.inputs.lap import _pandas

        pd = _pandas("Trajectory.to_dataframe")
        head, data = self.columns(output_units, input_units)
        df = pd.DataFrame(data[:, 1:], columns=head[1:], index=pd.Index(data[:, 0], name=head[0]))
        df.attrs.update({"method": self.method, "stage_residual": self.stage_residual})
        return df

    def to_parquet(self, path, output_units=None, input_units=None) -> None:
        """Write the trajectory as a Parquet file.

        The trajectory as a Parquet file (the columns of :meth:`columns`), written
        atomically. Needs pyarrow (``pip install damper-casadi[tables]``).

        Parameters
        ----------
        path : str or Path
            The Parquet file to write.
        output_units, input_units : sequence of str, optional
            As :meth:`columns`.
        """
        from damper_casadi.errors import InputDataError
        from damper_casadi.textfile import atomic_output

        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise InputDataError("Trajectory.to_parquet needs pyarrow: pip install 'damper-casadi[tables]'") from None
        head, data = self.columns(output_units, input_units)
        table = pa.table({h: data[:, j] for j, h in enumerate(head)},
                         metadata={"method": self.method, "written_by": "damper_casadi"})
        with atomic_output(path, "trajectory output", InputDataError) as tmp:
            pq.write_table(table, tmp)

    def state(self, name: str) -> np.ndarray:
        """The state ``name`` (a coordinate, or its rate ``<name>_dot``) at every sample.

        Parameters
        ----------
        name : str
            One of :attr:`state_names`.
        """
        return self.x[:, self.state_names.index(name)]

    def output(self, name: str) -> np.ndarray:
        """The output ``name`` at every sample, in its unit.

        Parameters
        ----------
        name : str
            One of :attr:`output_names` (``dW``, ``tyre_lf.load``, ...).
        """
        try:
            return self.y[:, self.output_names.index(name)]
        except ValueError:
            raise KeyError(f"no output '{name}'; outputs: {', '.join(self.output_names)}") from None

    def norm(self, name: str = "dW") -> float:
        """``sqrt(sum y_i^2)`` of output ``name`` over the samples (in the output's unit)."""
        return float(np.linalg.norm(self.output(name)))

    @property
    def dW_norm(self) -> float:
        """The thesis's weight-transfer norm ``||dW|| = sqrt(sum dW_i^2)`` [N] (Eq. 4.11)."""
        return float(np.linalg.norm(self.output("dW")))


def drive_inputs(model, lap: Lap, roads: WheelRoads | None, inputs: Mapping | None = None) -> np.ndarray:
    """The (samples x inputs) matrix of a model's inputs from a lap and roads; ``inputs``
    maps inputs that do not follow the naming convention
    (:mod:`damper_casadi.inputs.inputmap`)."""
    from damper_casadi.inputs import inputmap

    sources = inputmap.resolve_sources(model.topology.inputs, inputs, model.name)
    return inputmap.input_matrix(sources, lap, roads)


def initial_state(model, values: Mapping | None = None, u0=None) -> np.ndarray:
    """Static equilibrium with zero velocities: at rest with zero inputs, or, given the
    first sample's inputs ``u0`` (in the model's input order), the equilibrium under them --
    the quasi-static roll, pitch and wheel positions at the lap's initial accelerations and
    road heights."""
    vals = dict(model.values)
    vals.update(values or {})
    inputs = None
    if u0 is not None:
        names = model.dynamics.input_names
        u0 = np.asarray(u0, dtype=float).ravel()
        if u0.size != len(names):
            raise AnalysisError(f"model '{model.name}': {u0.size} initial inputs for {len(names)} inputs")
        inputs = dict(zip(names, u0))
    q0 = model.eom.static_equilibrium(vals, inputs=inputs)
    return np.concatenate([q0, np.zeros_like(q0)])


INITIAL_STATES = ("equilibrium", "rest")


def start_state(model, values: Mapping, U: np.ndarray, how: str = "equilibrium") -> np.ndarray:
    """The initial state of a simulation driven by the input matrix ``U`` (samples x inputs):
    ``"equilibrium"`` under the first sample's inputs, or ``"rest"`` (zero inputs, the
    thesis's start)."""
    if how not in INITIAL_STATES:
        raise AnalysisError(f"initial_state = {how!r}; allowed: {', '.join(INITIAL_STATES)}")
    return initial_state(model, values, U[0] if how == "equilibrium" and U.shape[0] else None)


def simulate(
    model,
    lap: Lap,
    roads: WheelRoads | None = None,
    values: Mapping | None = None,
    method: str = "rk4",
    x0: np.ndarray | None = None,
    compiled: bool | None = False,
    inputs: Mapping | None = None,
    newton: int = 3,
    initial: str = "rest",
    newton_jacobian: str = "full",
    check: bool = True,
    dynamics=None,
) -> Trajectory:
    """Simulate ``model`` over ``lap`` (its time grid is the step) and ``roads``.

    Parameters
    ----------
    model : damper_casadi.catalog.Model
    values : mapping, optional
        Parameter values overriding the model's set (SI).
    method : {"rk4", "radau2", "sdirk2", "cvodes"}
        A fixed-step integrator of the NLP (:mod:`damper_casadi.emit.integrators`), or CVODES
        with tight tolerances (the reference).
    x0 : array, optional
        Initial state; else ``initial``.
    initial : {"rest", "equilibrium"}
        Start at rest in static equilibrium with zero inputs (the thesis), or in the
        equilibrium under the first sample's inputs.
    newton : int
        Newton iterations per step of an implicit method (with the full Newton of the default
        ``newton_jacobian``, at least :data:`~damper_casadi.emit.integrators.FULL_NEWTON`).
    newton_jacobian : {"full", "frozen"}
        An implicit step's Newton Jacobian: at every iterate (converges where a knee damper
        crosses its knee inside a step) or at the step's start (the fits' cheaper iteration,
        to see what a fit's own step does).
    check : bool
        Refuse, with an error naming the time and the quantity, a trajectory that is not
        finite or physically impossible (a tyre load above :data:`MAX_LOAD_RATIO` times its
        largest static load, a spring deflection of more than :data:`MAX_DEFLECTION` m, a
        rotation past :data:`MAX_ANGLE` rad), or an implicit step whose stage residual exceeds
        :data:`~damper_casadi.emit.integrators.STAGE_RESIDUAL_TOL`. ``False`` returns it as it is.
    compiled : bool or None
        Take the RK4 step (and the outputs) as generated C from the build cache
        (:func:`damper_casadi.compiled.build.compiled`); same numbers, several times faster.
        ``None``: compiled when that can be done, else in CasADi's virtual machine.
    inputs : mapping, optional
        Input name -> source (``"lap.ay"``, ``"road.lf"``, ``"0 m"``) for inputs that do
        not follow the naming convention (:mod:`damper_casadi.inputs.inputmap`).
    dynamics : Dynamics or FilteredDynamics, optional
        The model's dynamics with signal filters appended
        (:mod:`damper_casadi.emit.filtered`: a fit's frequency weighting), integrated with the
        car by the same step; the trajectory then holds the filters' states and outputs too
        (an ``x0`` of the car alone starts every filter at rest).
    """
    dyn = dynamics if dynamics is not None else model.dynamics
    vals = dict(model.values)
    if values:
        unknown = [k for k in values if k not in dyn.param_names]
        if unknown:
            raise InputDataError(
                f"model '{model.name}' has no parameter(s) {', '.join(unknown)}; parameters: {', '.join(dyn.param_names)}"
            )
        vals.update({k: float(v) for k, v in values.items()})
    p = dyn.parameter_vector(vals)
    U = drive_inputs(model, lap, roads, inputs)
    if x0 is None:
        x0 = start_state(model, vals, U, initial)
    if np.size(x0) == model.dynamics.nx:  # the car's state: every filter at rest
        x0 = dyn.augment(x0)
    from damper_casadi.emit.integrators import FULL_NEWTON, IMPLICIT, INTEGRATORS, check_jacobian

    if method not in (*INTEGRATORS, "cvodes"):
        raise AnalysisError(f"simulation method {method!r}: allowed {', '.join((*INTEGRATORS, 'cvodes'))}")
    check_jacobian(newton_jacobian)
    if method in IMPLICIT and newton_jacobian == "full":
        newton = max(int(newton), FULL_NEWTON)
    jac = newton_jacobian if method in IMPLICIT else "frozen"
    if method in INTEGRATORS and compiled is not False:
        done = _simulate_compiled(model, lap, x0, U, p, method, newton, jac, compiled, dyn)
        if done is not None:
            X, Y, residuals = done
            return _checked(model, lap, X, Y, U, method, check, residuals, jac, dyn)
        compiled = False  # no compiler (or a failing one): the same failure would follow for the step
    X, Y, residuals = _simulate_graph(model, lap, x0, U, p, method, newton, jac, compiled, dyn)
    return _checked(model, lap, X, Y, U, method, check, residuals, jac, dyn)


def _simulate_compiled(model, lap, x0, U, p, method, newton, jac, compiled, dyn):
    """The whole lap as one compiled sweep: ``(X, Y, stage residuals or None)``, or None where
    no compiled sweep can be had. A full-Newton step its fixed iterations left unconverged (a
    sharp knee crossed inside it) is done again with every step iterated to convergence."""
    from damper_casadi.emit.integrators import IMPLICIT, STAGE_RESIDUAL_TOL

    h = lap.dt
    sweep, _ = _compiled_simulation(dyn, method, newton, jac, required=compiled is True)
    if sweep is None:
        return None
    X, _, Yk = sweep.forward(x0, U[:-1].T, p, h, store=True)
    residuals = None
    if method in IMPLICIT:
        Yk, residuals = Yk[:-1], np.asarray(Yk[-1]).ravel()
    if residuals is not None and jac == "full" and not float(np.max(residuals, initial=0.0)) <= STAGE_RESIDUAL_TOL:
        conv, _ = _compiled_simulation(dyn, method, newton, jac, required=compiled is True, converged=True)
        if conv is not None:
            X, _, Yk = conv.forward(x0, U[:-1].T, p, h, store=True)
            residuals = np.asarray(X.residuals)
            X = np.asarray(X)
    _check_finite(X, model, lap, h, method)
    y_last = np.array(dyn.outputs(X[:, -1], U[-1], p)).ravel()
    return X, np.column_stack([Yk, y_last]), residuals


def _simulate_graph(model, lap, x0, U, p, method, newton, jac, compiled, dyn):
    """The lap through CasADi's graphs (the step compiled where asked), or CVODES:
    ``(X, Y, stage residuals or None)``."""
    from damper_casadi.emit.integrators import IMPLICIT, INTEGRATORS, step_function, step_with_residual

    n, h = lap.n, lap.dt
    implicit = method in IMPLICIT
    if method == "cvodes":
        step = dyn.rk4_step
    else:  # an implicit step also gives its stage residual, from the same Newton solve
        step = step_with_residual(dyn, method, newton, jac) if implicit else step_function(dyn, method, newton, jac)
    outputs = dyn.outputs
    if compiled is not False:
        from damper_casadi.compiled.build import maybe_compiled

        step, error = maybe_compiled(step, required=compiled is True, derivatives=0)
        if error is None:
            outputs, _ = maybe_compiled(outputs, required=compiled is True, derivatives=0)
    residuals = None
    if method in INTEGRATORS:
        F = step.mapaccum(f"{method}_sim", n - 1)
        out = F(x0, U[:-1].T, p, h)
        if implicit:
            out, residuals = out[0], np.array(out[1]).ravel()
        X = np.column_stack([x0, np.array(out)])  # nx x n
    else:
        x = ca.SX.sym("x", dyn.nx)
        u = ca.SX.sym("u", len(dyn.input_names))
        ps = ca.SX.sym("p", len(p))
        dae = {"x": x, "p": ca.vertcat(u, ps), "ode": dyn.rhs(x, u, ps)}
        integ = ca.integrator("cvodes_step", "cvodes", dae, 0.0, h, {"abstol": 1e-10, "reltol": 1e-10})
        F = integ.mapaccum("cvodes_sim", n - 1)
        res = F(x0=x0, p=np.vstack([U[:-1].T, np.tile(p[:, None], (1, n - 1))]))
        X = np.column_stack([x0, np.array(res["xf"])])
    _check_finite(X, model, lap, h, method)
    return X, np.array(outputs.map(n)(X, U.T, p)), residuals


#: a tyre load past this many times the largest static tyre load is a blown-up simulation
MAX_LOAD_RATIO = 100.0
#: a spring deflection [m] past this is a blown-up simulation (a car's travel is centimetres)
MAX_DEFLECTION = 1.0
#: a rotation [rad] past this (57 degrees of roll or pitch) is a blown-up simulation
MAX_ANGLE = 1.0


def _fix(method: str) -> str:
    if method == "rk4":
        return "rk4 is unstable at this damping and step: use method='radau2' (the L-stable step) or a shorter dt"
    return "use a shorter dt"


def _check_finite(X, model, lap, h, method="rk4") -> None:
    """A non-finite state is always an error (``check=False`` or not)."""
    if not np.all(np.isfinite(X)):
        k = int(np.nonzero(~np.all(np.isfinite(X), axis=0))[0][0])
        raise AnalysisError(f"simulation of '{model.name}' diverged at t = {lap.t[k]:.3f} s ({method}, step "
                            f"{h * 1000:.3g} ms): {_fix(method)}")


def _checked(model, lap, X, Y, U, method, check, residuals=None, jacobian="full", dyn=None) -> Trajectory:
    """The trajectory, after the checks of :func:`simulate` (``check``); ``residuals``: an
    implicit step's stage residual at each step."""
    from damper_casadi.emit.integrators import STAGE_RESIDUAL_TOL
    from damper_casadi.symbolic import Spring, Tyre

    dyn = dyn if dyn is not None else model.dynamics
    res, res_t = 0.0, float("nan")
    if residuals is not None and residuals.size:
        k = int(np.argmax(residuals))
        res, res_t = float(residuals[k]), float(lap.t[k])
    tr = Trajectory(
        t=np.asarray(lap.t), x=X.T, y=Y.T, u=U, state_names=dyn.state_names,
        output_names=dyn.output_names, input_names=dyn.input_names, method=method,
        coordinate_roles=tuple(c.role for c in model.topology.coordinates),
        coordinate_kinds=tuple(c.kind for c in model.topology.coordinates),
        stage_residual=res, stage_residual_t=res_t, output_units=tuple(dyn.output_units),
        input_units=tuple(i.unit for i in model.topology.inputs),
    )
    if not check:
        return tr
    where = f"simulation of '{model.name}' ({method}, step {lap.dt * 1000:.3g} ms)"
    elements = model.topology.elements
    tyres = [f"{e.name}.load" for e in elements if isinstance(e, Tyre) and f"{e.name}.load" in dyn.output_names]
    if tyres:
        loads = np.abs(np.column_stack([tr.output(t) for t in tyres]))
        static = max(float(np.max(loads[0])), 1.0)
        i, j = np.unravel_index(int(np.argmax(loads)), loads.shape)
        if loads[i, j] > MAX_LOAD_RATIO * static:
            raise AnalysisError(f"{where} blew up: {tyres[j]} reaches {loads[i, j]:.3g} N at t = {tr.t[i]:.3f} s, "
                                f"{loads[i, j] / static:.3g} times the largest static tyre load ({static:.4g} N); "
                                f"{_fix(method)}")
    springs = [f"{e.name}.deflection" for e in elements
               if isinstance(e, Spring) and not getattr(e, "angular", False) and f"{e.name}.deflection" in dyn.output_names]
    if springs:
        d = np.abs(np.column_stack([tr.output(s) for s in springs]))
        i, j = np.unravel_index(int(np.argmax(d)), d.shape)
        if d[i, j] > MAX_DEFLECTION:
            raise AnalysisError(f"{where} blew up: {springs[j]} deflects {d[i, j]:.3g} m at t = {tr.t[i]:.3f} s "
                                f"(more than {MAX_DEFLECTION:g} m); {_fix(method)}")
    coords = model.topology.coordinates
    for k, c in enumerate(coords):
        if c.kind == "rotation":
            a = np.abs(X[k])
            top = int(np.argmax(a))
            if a[top] > MAX_ANGLE:
                raise AnalysisError(f"{where} blew up: {c.name} reaches {a[top]:.3g} rad at t = {tr.t[top]:.3f} s "
                                    f"(more than {MAX_ANGLE:g} rad); {_fix(method)}")
    if res > STAGE_RESIDUAL_TOL:
        raise AnalysisError(
            f"{where}: the implicit step's Newton iterations do not converge at t = {res_t:.3f} s (stage residual "
            f"{res:.2g} > {STAGE_RESIDUAL_TOL:g}; a knee damper crossing its knee inside a step?): "
            + ("use newton_jacobian='full' or " if jacobian == "frozen" else "use more Newton iterations or ")
            + "a shorter dt")
    return tr


_SIM_STEPS: dict = {}


#: a compiled simulation's optimisation: it runs a few laps per fit (the start, the optimum, its
#: check at half the step), so its compile is most of its cost: the full car's 0.6-0.9 MB loops
#: compiled in 7-14 s each at -O1/-O2, a third of a cold ``run``'s compiling
SIMULATION_CFLAGS = ("-O0",)


def _compiled_simulation(dyn, method: str, newton: int, jacobian: str = "frozen", required: bool = False,
                         converged: bool = False):
    """The whole simulation as one C loop (:mod:`damper_casadi.compiled.lap_sweep`): each step's
    next state and its outputs at the step's start; ``(sweep, None)``, or ``(None, reason)``
    when it cannot be compiled and is not ``required``. ``converged`` (an implicit method with
    the full Jacobian): every step iterated to convergence by the fits' own driver instead of
    the fixed ``newton`` iterations (built only where those leave a step unconverged)."""
    from damper_casadi.compiled.lap_sweep import compiled_sweep
    from damper_casadi.emit.dynamics import SX_OPTIONS
    from damper_casadi.emit.integrators import IMPLICIT, step_function, step_with_residual
    from damper_casadi.errors import CodegenError

    key = (id(dyn), method, newton, jacobian)
    hit = _SIM_STEPS.get(key)
    if hit is None or hit["dyn"] is not dyn:
        x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", len(dyn.input_names))
        ps, hs = ca.SX.sym("p", len(dyn.param_names)), ca.SX.sym("h")
        outs = dyn.outputs(x, u, ps)
        rows = outs
        if method in IMPLICIT:  # the step's stage residual, from the same Newton solve, as one more row
            x_next, res = step_with_residual(dyn, method, newton, jacobian)(x, u, ps, hs)
            rows = ca.vertcat(outs, res)
        else:
            x_next = step_function(dyn, method, newton, jacobian)(x, u, ps, hs)
        args = [x, u, ps, hs]
        hit = _SIM_STEPS[key] = {
            "dyn": dyn, "fn": ca.Function(f"sim_{method}", args, [x_next, rows], SX_OPTIONS),
            # the converged simulation's step and its outputs (the contributions it stores)
            "step": ca.Function(f"sim_{method}_c", args, [x_next, outs], SX_OPTIONS),
            "outputs": ca.Function("sim_outputs", args, [outs], SX_OPTIONS)}
    try:
        if converged:
            if "converged" not in hit:
                from damper_casadi.compiled.lap_sweep import CompiledSweep, ImplicitSweepStep
                from damper_casadi.emit.integrators import implicit_step

                imp = ImplicitSweepStep(implicit_step(dyn, method, newton, jacobian), len(dyn.input_names),
                                        hit["outputs"])
                hit["converged"] = CompiledSweep(hit["step"], "dc_sim_ift", adjoint=False, implicit=imp,
                                                 cflags=SIMULATION_CFLAGS)
            return hit["converged"], None
        return compiled_sweep(hit["fn"], "dc_sim", adjoint=False, cflags=SIMULATION_CFLAGS), None
    except CodegenError as e:
        if required:
            raise
        return None, str(e)


class _CallableModule(types.ModuleType):
    """This module, callable as :func:`simulate`: importing ``damper_casadi.simulate`` makes the
    package's name ``simulate`` this module (Python's import system sets it), so that
    ``from damper_casadi import simulate`` gives the module once anything imported it; called,
    it is the function all the same."""

    def __call__(self, *args, **kwargs):
        return simulate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
