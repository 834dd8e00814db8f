"""Simulation of a model over a lap and road, from static equilibrium: the fixed steps the fits
use (``rk4``, and the implicit ``radau2`` and ``sdirk2``; compiled where a compiler is present)
and CVODES (the accuracy reference).

The input is held constant over each step (zero-order hold of the lap's samples).
"""

from __future__ import annotations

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

    def state(self, name: str) -> np.ndarray:
        return self.x[:, self.state_names.index(name)]

    def output(self, name: str) -> np.ndarray:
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
        Newton iterations per step of an implicit method.
    compiled : bool or None
        Take the RK4 step (and the outputs) as generated C from the build cache
        (:func:`damper_casadi.compiled.build.compiled`); same numbers, several times faster.
        ``None``: compiled when that can be done, else in CasADi's virtual machine.
    inputs : mapping, optional
        Input name -> source (``"lap.ay"``, ``"road.lf"``, ``"0 m"``) for inputs that do
        not follow the naming convention (:mod:`damper_casadi.inputs.inputmap`).
    """
    dyn = model.dynamics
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
    n = lap.n
    h = lap.dt
    if x0 is None:
        x0 = start_state(model, vals, U, initial)
    from damper_casadi.emit.integrators import INTEGRATORS, step_function

    if method not in (*INTEGRATORS, "cvodes"):
        raise AnalysisError(f"simulation method {method!r}: allowed {', '.join((*INTEGRATORS, 'cvodes'))}")
    if method in INTEGRATORS and compiled is not False:
        sweep, _ = _compiled_simulation(dyn, method, newton, required=compiled is True)
        if sweep is None:  # no compiler (or a failing one): the same failure would follow for the step
            compiled = False
        else:
            X, _, Yk = sweep.forward(x0, U[:-1].T, p, h, store=True)
            _check_finite(X, model, lap, h)
            y_last = np.array(dyn.outputs(X[:, -1], U[-1], p)).ravel()
            return _trajectory(model, lap, X, np.column_stack([Yk, y_last]), U, method)
    step = step_function(dyn, method, newton) if method != "cvodes" else dyn.rk4_step
    outputs = dyn.outputs
    if compiled is not False:
        from damper_casadi.compiled.build import maybe_compiled

        step, error = maybe_compiled(step, required=compiled is True, derivatives=0)
        if error is None:
            outputs, _ = maybe_compiled(outputs, required=compiled is True, derivatives=0)
    if method in INTEGRATORS:
        F = step.mapaccum(f"{method}_sim", n - 1)
        X = np.array(F(x0, U[:-1].T, p, h))  # nx x (n-1)
        X = np.column_stack([x0, X])
    elif method == "cvodes":
        x = ca.SX.sym("x", dyn.nx)
        u = ca.SX.sym("u", len(dyn.input_names))
        ps = ca.SX.sym("p", len(p))
        dae = {"x": x, "p": ca.vertcat(u, ps), "ode": dyn.rhs(x, u, ps)}
        integ = ca.integrator("cvodes_step", "cvodes", dae, 0.0, h, {"abstol": 1e-10, "reltol": 1e-10})
        F = integ.mapaccum("cvodes_sim", n - 1)
        res = F(x0=x0, p=np.vstack([U[:-1].T, np.tile(p[:, None], (1, n - 1))]))
        X = np.column_stack([x0, np.array(res["xf"])])
    _check_finite(X, model, lap, h)
    Y = np.array(outputs.map(n)(X, U.T, p))
    return _trajectory(model, lap, X, Y, U, method)


def _check_finite(X, model, lap, h) -> None:
    if not np.all(np.isfinite(X)):
        k = int(np.nonzero(~np.all(np.isfinite(X), axis=0))[0][0])
        raise AnalysisError(f"simulation of '{model.name}' diverged at t = {lap.t[k]:.3f} s (step {h} s too long?)")


def _trajectory(model, lap, X, Y, U, method) -> Trajectory:
    dyn = model.dynamics
    return Trajectory(
        t=np.asarray(lap.t), x=X.T, y=Y.T, u=U, state_names=dyn.state_names,
        output_names=dyn.output_names, input_names=dyn.input_names, method=method,
        coordinate_roles=tuple(c.role for c in model.topology.coordinates),
        coordinate_kinds=tuple(c.kind for c in model.topology.coordinates),
    )


_SIM_STEPS: dict = {}


def _compiled_simulation(dyn, method: str, newton: int, required: bool):
    """The whole simulation as one C loop (:mod:`damper_casadi.compiled.lap_sweep`): each step's
    next state and its outputs at the step's start; ``(sweep, None)``, or ``(None, reason)``
    when it cannot be compiled and is not ``required``."""
    from damper_casadi.compiled.lap_sweep import compiled_sweep
    from damper_casadi.emit.integrators import step_function
    from damper_casadi.errors import CodegenError

    key = (id(dyn), method, newton)
    hit = _SIM_STEPS.get(key)
    if hit is None or hit[0] is not dyn:
        from damper_casadi.emit.dynamics import SX_OPTIONS

        advance = step_function(dyn, method, newton)
        x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", len(dyn.input_names))
        ps, hs = ca.SX.sym("p", len(dyn.param_names)), ca.SX.sym("h")
        fn = ca.Function(f"sim_{method}", [x, u, ps, hs], [advance(x, u, ps, hs), dyn.outputs(x, u, ps)],
                         SX_OPTIONS)
        hit = _SIM_STEPS[key] = (dyn, fn)
    try:
        return compiled_sweep(hit[1], "dc_sim", adjoint=False), None
    except CodegenError as e:
        if required:
            raise
        return None, str(e)
