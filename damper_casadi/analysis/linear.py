"""State-space linearisation of any model about its static equilibrium.

``xdot = A x + B u``, ``y = Cy x + Dy u`` with ``x = [q; qd]`` (deviations from
equilibrium), from CasADi's exact Jacobians of the emitted right-hand side and outputs at
``(x0, u = 0, p)``. Inerters are in the mass matrix, so they are in ``A``; outputs that use
accelerations (inerter forces) are linearised through the solved accelerations.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from damper_casadi.errors import AnalysisError


@dataclass(frozen=True)
class StateSpace:
    """A model linearised about static equilibrium (SI, or the set's raw units)."""

    A: np.ndarray
    B: np.ndarray
    Cy: np.ndarray
    Dy: np.ndarray
    x0: np.ndarray
    state_names: tuple
    input_names: tuple
    output_names: tuple
    output_units: tuple
    coordinates: tuple

    @property
    def n(self) -> int:
        return len(self.coordinates)

    def input_index(self, name: str) -> int:
        try:
            return self.input_names.index(name)
        except ValueError:
            raise AnalysisError(f"no input '{name}'; inputs: {', '.join(self.input_names)}") from None

    def output_index(self, name: str) -> int:
        try:
            return self.output_names.index(name)
        except ValueError:
            raise AnalysisError(f"no output '{name}'; outputs: {', '.join(self.output_names)}") from None

    def to_control(self, name: str | None = None):
        """The linear model as a python-control state-space system (``control.StateSpace``)
        with its states, inputs and outputs named as here (``zlf``, ``zlf_dot``; ``road_lf``,
        ``ay``; ``dW``), a ``.`` as ``_`` (python-control keeps ``.`` for subsystems:
        ``tyre_lf.load`` is ``tyre_lf_load``), so ``sys["tyre_lf_load", "road_lf"]`` picks a
        channel and ``control.bode_plot``, ``control.lqr`` and ``control.interconnect`` take it.
        Needs python-control (``pip install 'damper-casadi[control]'``).

        Parameters
        ----------
        name : str, optional
            The system's name (python-control's ``name``).

        Returns
        -------
        control.StateSpace
        """
        try:
            import control
        except ImportError:
            raise AnalysisError("StateSpace.to_control needs python-control: pip install 'damper-casadi[control]' "
                                "(or control)") from None
        names = {}
        for kind, given in (("states", self.state_names), ("inputs", self.input_names),
                            ("outputs", self.output_names)):
            mapped = [str(n).replace(".", "_") for n in given]
            if len(set(mapped)) < len(mapped):
                twice = sorted({m for m in mapped if mapped.count(m) > 1})
                raise AnalysisError(f"to_control: {kind} {', '.join(twice)} would be named twice once '.' is '_'")
            names[kind] = mapped
        return control.ss(self.A, self.B, self.Cy, self.Dy, **names, **({"name": name} if name else {}))


@functools.lru_cache(maxsize=16)
def _jacobian_function(dyn) -> ca.Function:
    x = ca.SX.sym("x", dyn.nx)
    u = ca.SX.sym("u", len(dyn.input_names))
    p = ca.SX.sym("p", len(dyn.param_names))
    f = dyn.rhs(x, u, p)
    y = dyn.outputs(x, u, p)
    return ca.Function("linearise", [x, u, p],
                       [ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(y, x), ca.jacobian(y, u)])


@functools.lru_cache(maxsize=16)
def _mck_function(dyn) -> ca.Function:
    n = dyn.nx // 2
    q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
    u = ca.SX.sym("u", len(dyn.input_names))
    p = ca.SX.sym("p", len(dyn.param_names))
    F = dyn.forcing(q, qd, u, p)
    return ca.Function("mck", [q, qd, u, p], [F, dyn.mass_matrix(q, p), -ca.jacobian(F, qd), -ca.jacobian(F, q),
                                              ca.jacobian(F, u)])


def linearise(model, values: dict, tol: float = 1e-10, max_iter: int = 50):
    """``M qdd + C qd + K q = B u`` about the static equilibrium under zero inputs at numeric
    ``values``: :meth:`~damper_casadi.symbolic.lagrange.EquationsOfMotion.linearise` with the
    equilibrium and the Jacobians from CasADi's exact derivatives of the emitted model instead of
    SymPy's symbolic ones (a few milliseconds against 1-3 s for the full car at a model's first
    linearisation; the same numbers to rounding, tested). Returns a
    :class:`~damper_casadi.symbolic.lagrange.LinearModel` of NumPy arrays."""
    from damper_casadi.symbolic.lagrange import LinearModel, newton_equilibrium

    dyn = model.dynamics
    f = _mck_function(dyn)
    n = dyn.nx // 2
    pv = dyn.parameter_vector(values)
    uv, zero = np.zeros(len(dyn.input_names)), np.zeros(n)

    def at(q):
        return [np.array(a, dtype=float) for a in f(q, zero, uv, pv)]

    q = newton_equilibrium(lambda q: at(q)[0], lambda q: -at(q)[3], n, model.name, tol, max_iter,  # dF/dq = -K
                           free=model.topology.free_coordinates)
    _, M, C, K, B = at(q)
    return LinearModel(coordinates=model.topology.coordinates, inputs=model.topology.inputs, M=M, C=C, K=K,
                       B=B.reshape(n, len(uv)), q0=q, u0=uv)


def jacobian_function(model) -> ca.Function:
    """``(x, u, p) -> (A, B, Cy, Dy)`` of a model (built once per model)."""
    return _jacobian_function(model.dynamics)


def state_space(model, values: dict | None = None, x0: np.ndarray | None = None) -> StateSpace:
    """Linearise ``model`` about static equilibrium at ``values`` (the set's by default)."""
    from damper_casadi.simulate import initial_state

    dyn = model.dynamics
    vals = dict(model.values)
    vals.update(values or {})
    if x0 is None:
        x0 = initial_state(model, vals)
    p = dyn.parameter_vector(vals)
    problem = mass_matrix_problem(model, vals, np.asarray(x0)[: len(model.topology.coordinates)])
    if problem:
        raise AnalysisError(problem)
    A, B, Cy, Dy = (np.array(m) for m in jacobian_function(model)(x0, np.zeros(len(dyn.input_names)), p))
    if not np.all(np.isfinite(A)):
        raise AnalysisError(f"model '{model.name}': the linearisation is not finite at these parameters")
    return StateSpace(A, B, Cy, Dy, np.asarray(x0), dyn.state_names, dyn.input_names, dyn.output_names,
                      dyn.output_units, tuple(model.topology.coordinates))


def mass_matrix_problem(model, values: dict, q: np.ndarray | None = None) -> str | None:
    """Why the mass matrix is singular at ``values`` (and coordinates ``q``), or None.

    Names each coordinate whose mass-matrix row vanishes and the parameters that vanish
    with it (a massless node whose inerter was given ``b = 0``), with what to do about it.
    """
    dyn = model.dynamics
    coords = model.topology.coordinates
    q = np.zeros(len(coords)) if q is None else np.asarray(q, dtype=float)
    M = np.array(dyn.mass_matrix(q, dyn.parameter_vector(values)))
    scale = max(float(np.max(np.abs(np.diag(M)))), 1e-300)
    if np.all(np.isfinite(M)) and np.linalg.cond(M) < 1e12:
        return None
    eom = model.eom
    parts = []
    for i, c in enumerate(coords):
        if np.max(np.abs(M[i])) > 1e-12 * scale:
            continue
        syms = sorted(eom.M[i, i].free_symbols - set(eom.q), key=lambda s: s.name)
        zero = [f"{s.name} = {values[s.name]:g}" for s in syms if s.name in values and values[s.name] == 0]
        why = f" with {' and '.join(zero)}" if zero else ""
        parts.append(f"coordinate '{c.name}' has no mass and no inertance{why}")
    if not parts:
        return (f"model '{model.name}': the mass matrix is singular at these parameters (condition number "
                f"{np.linalg.cond(M):.3g}): some combination of coordinates carries no mass or inertance")
    return (f"model '{model.name}': the mass matrix is singular: " + "; ".join(parts)
            + ". Give such a node a small mass, or bound its inertance above 0")
