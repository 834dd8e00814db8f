"""Lagrangian derivation: Topology -> EquationsOfMotion ``M(q, p) qdd = F(q, qd, u, p)``.

With ``T = 1/2 qd^T M(q) qd`` (bodies and inerters), ``V`` (springs and gravity) and
generalised forces ``Q`` (dampers, tyres, external forces and moments), Lagrange's
equations give

    M(q) qdd = Q - dV/dq - (sum_k d(M qd)/dq_k qd_k - dT/dq)

The last bracket (Coriolis and centrifugal terms) vanishes for small-angle models. The
mass matrix and forcing are kept apart and unsolved: solving ``M qdd = F`` symbolically
swells expressions for seven or more coordinates.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import sympy as sp

from damper_casadi.errors import AnalysisError, TopologyError
from damper_casadi.symbolic.elements import (
    BumpStop,
    Damper,
    Force,
    Inerter,
    LinearDamperLaw,
    Moment,
    Output,
    Spring,
    Tyre,
)
from damper_casadi.symbolic.topology import Topology


@dataclass(frozen=True)
class LinearModel:
    """``M qdd + C qd + K q = B u`` about a static equilibrium ``q0`` (with ``u0``).

    Matrices are SymPy matrices when linearised symbolically and NumPy arrays when
    linearised at numeric parameter values.
    """

    coordinates: tuple
    inputs: tuple
    M: object
    C: object
    K: object
    B: object
    q0: object
    u0: object


@dataclass(frozen=True)
class EquationsOfMotion:
    """Equations of motion ``M(q, p) qdd = F(q, qd, u, p)`` with named outputs.

    Attributes
    ----------
    topology : Topology
    q, qd, qdd, u, p : tuple of sympy.Symbol
        Coordinates, velocities, accelerations, inputs and parameters (vector orders).
    M : sympy.ImmutableMatrix
        Mass matrix, inerters included.
    F : sympy.ImmutableMatrix
        Forcing vector.
    T, V : sympy.Expr
        Kinetic and potential energy.
    outputs : tuple of Output
        Named outputs; they may use ``qdd`` (inerter forces), which callers obtain from
        ``M qdd = F``.
    F_held : sympy.ImmutableMatrix, optional
        ``F`` with the force of each damper whose law is not linear as a symbol (``held``:
        ``(symbol, force, rate, law)`` per damper, its law's force at its extension rate): the
        linearisation differentiates it by the chain rule, so its cost does not grow with the law.
    """

    topology: Topology
    q: tuple
    qd: tuple
    qdd: tuple
    u: tuple
    p: tuple
    M: sp.ImmutableMatrix
    F: sp.ImmutableMatrix
    T: sp.Expr
    V: sp.Expr
    outputs: tuple
    F_held: sp.ImmutableMatrix | None = None
    held: tuple = ()

    # --- access -----------------------------------------------------------------------

    @property
    def n(self) -> int:
        return len(self.q)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    def output(self, name: str) -> Output:
        for o in self.outputs:
            if o.name == name:
                return o
        raise KeyError(
            f"model '{self.topology.name}' has no output '{name}'; outputs: {', '.join(self.output_names)}"
        )

    def parameter_vector(self, values: Mapping) -> np.ndarray:
        """The parameter vector in ``p`` order from a mapping keyed by symbol or name."""
        by_name = {str(k): float(v) for k, v in values.items()}
        missing = [s.name for s in self.p if s.name not in by_name]
        if missing:
            raise AnalysisError(
                f"model '{self.topology.name}' needs values for parameter(s) {', '.join(missing)}"
            )
        return np.array([by_name[s.name] for s in self.p], dtype=float)

    def _subs_params(self, values: Mapping) -> dict:
        pv = self.parameter_vector(values)
        return dict(zip(self.p, (sp.Float(v, 17) for v in pv)))

    # --- static equilibrium -------------------------------------------------------------

    def static_equilibrium(
        self,
        values: Mapping,
        inputs: Mapping | None = None,
        tol: float = 1e-10,
        max_iter: int = 50,
    ) -> np.ndarray:
        """Coordinates at rest under gravity and constant inputs (zero by default).

        Newton's method on ``F(q, 0, u, p) = 0`` from ``q = 0``, with the exact Jacobian.

        Raises
        ------
        AnalysisError
            If the stiffness at the iterate is singular or Newton does not converge.
        """
        pv = self.parameter_vector(values)
        uv = np.zeros(len(self.u))
        if inputs:
            names = [s.name for s in self.u]
            for k, v in inputs.items():
                if str(k) not in names:
                    raise AnalysisError(f"model '{self.topology.name}' has no input '{k}'")
                uv[names.index(str(k))] = float(v)
        f, J = self._static_functions
        return newton_equilibrium(lambda q: f(q, uv, pv), lambda q: J(q, uv, pv), self.n, self.topology.name,
                                  tol, max_iter, free=self.topology.free_coordinates)

    @functools.cached_property
    def _static_functions(self):
        """Lambdified ``F(q, 0, u, p)`` and its Jacobian in q (built once: lambdify is slow)."""
        zero_qd = {s: 0 for s in self.qd}
        F0 = self._forcing.subs(zero_qd).xreplace(self._held_at_rest)
        args = [self.q, self.u, self.p]
        return sp.lambdify(args, F0, "numpy"), sp.lambdify(args, F0.jacobian(self.q), "numpy")

    # --- linearisation ------------------------------------------------------------------

    @functools.cached_property
    def _linear_functions(self):
        """Lambdified M, C, K, B of ``(q, u, p)`` (built once)."""
        Kx, Cx, Bx = self._jacobians
        return sp.lambdify([self.q, self.u, self.p], [self.M, Cx, Kx, Bx], "numpy")

    @property
    def _forcing(self):
        """``F``, its non-linear laws' forces held as symbols where there are any (``F_held``)."""
        return self.F_held if self.held else self.F

    @functools.cached_property
    def _held_at_rest(self) -> dict:
        """Each held force's symbol -> its law at zero rate (empty without held forces)."""
        zero_qd = {s: 0 for s in self.qd}
        return {s: f.subs(zero_qd) for s, f, _, _ in self.held}

    @functools.cached_property
    def _jacobians(self):
        zero_qd = {s: 0 for s in self.qd}
        F = self._forcing
        Fq = F.jacobian(self.q)
        Fqd = F.jacobian(self.qd)
        Fu = F.jacobian(self.u) if self.u else sp.zeros(self.n, 0)
        if self.held:
            # chain rule through each held force f = law(v), v = (d extension/dq) qd: at rest
            # (qd = 0) df/dq = law'(0) dv/dq = 0 and df/dqd = law'(0) d extension/dq
            from damper_casadi.symbolic.elements import small_signal_slope

            for sym, _, rate, law in self.held:
                dF = F.diff(sym)
                Fqd += dF * (small_signal_slope(law) * sp.Matrix([[sp.diff(rate, v) for v in self.qd]]))
            Fq, Fqd, Fu = (m.xreplace(self._held_at_rest) for m in (Fq, Fqd, Fu))
        return (
            (-Fq).subs(zero_qd),
            (-Fqd).subs(zero_qd),
            Fu.subs(zero_qd),
        )

    def linearise(self, values: Mapping | None = None) -> LinearModel:
        """Linearise about static equilibrium with zero inputs.

        Parameters
        ----------
        values : mapping, optional
            Parameter values (by symbol or name). Without them the result is symbolic,
            which requires the Jacobians not to depend on the coordinates (true for linear
            springs, tyres without lift-off and small angles); otherwise give values.
        """
        Kx, Cx, Bx = self._jacobians
        zero_u = {s: 0 for s in self.u}
        if values is None:
            dep = (Kx.free_symbols | Cx.free_symbols | Bx.free_symbols | self.M.free_symbols) & set(
                self.q
            )
            if dep:
                raise AnalysisError(
                    f"model '{self.topology.name}' is nonlinear in {', '.join(sorted(map(str, dep)))}: "
                    "give parameter values to linearise about the numeric static equilibrium"
                )
            return LinearModel(
                coordinates=self.topology.coordinates,
                inputs=self.topology.inputs,
                M=sp.ImmutableMatrix(self.M.subs(zero_u)),
                C=sp.ImmutableMatrix(Cx.subs(zero_u)),
                K=sp.ImmutableMatrix(Kx.subs(zero_u)),
                B=sp.ImmutableMatrix(Bx.subs(zero_u)),
                q0=None,
                u0=None,
            )
        q0 = self.static_equilibrium(values)
        pv = self.parameter_vector(values)
        uv = np.zeros(len(self.u))
        M, C, K, B = (np.asarray(a, dtype=float).reshape(m.shape)
                      for a, m in zip(self._linear_functions(q0, uv, pv), (self.M, Cx, Kx, Bx)))
        return LinearModel(
            coordinates=self.topology.coordinates,
            inputs=self.topology.inputs,
            M=M,
            C=C,
            K=K,
            B=B,
            q0=q0,
            u0=uv,
        )


def newton_equilibrium(f, J, n: int, name: str, tol: float = 1e-10, max_iter: int = 50,
                       free: tuple = ()) -> np.ndarray:
    """Newton's method on ``f(q) = 0`` (the forcing at rest) from ``q = 0`` with the Jacobian
    ``J(q)``, to ``tol`` times the first residual's size (at least 1); ``name`` is the model's.
    The coordinates ``free`` (indices of coordinates no spring holds) stay at 0: the Newton
    steps solve for the others.

    Raises
    ------
    AnalysisError
        If the Jacobian at an iterate is singular or Newton does not converge.
    """
    x = np.zeros(n)
    scale = 1.0
    solved = np.array([i for i in range(n) if i not in set(free)], dtype=int)
    for it in range(max_iter):
        r = np.asarray(f(x), dtype=float).ravel()
        if it == 0:
            scale = max(1.0, float(np.max(np.abs(r))))
        if np.max(np.abs(r)) <= tol * scale:
            return x
        Jx = np.asarray(J(x), dtype=float)
        try:
            x[solved] += np.linalg.solve(Jx[np.ix_(solved, solved)], -r[solved])
        except np.linalg.LinAlgError:
            raise AnalysisError(
                f"model '{name}': the stiffness matrix is singular at the "
                "static-equilibrium iterate (a coordinate without a spring path to ground?)"
            ) from None
    raise AnalysisError(
        f"model '{name}': static equilibrium did not converge in {max_iter} "
        f"Newton steps (residual {np.max(np.abs(r)):.3g})"
    )


def _grad(expr: sp.Expr, q: tuple) -> list[sp.Expr]:
    return [sp.diff(expr, s) for s in q]


def _rate(expr: sp.Expr, q: tuple, qd: tuple) -> sp.Expr:
    return sp.Add(*[sp.diff(expr, s) * v for s, v in zip(q, qd)])


def derive(topology: Topology, simplify: bool = True) -> EquationsOfMotion:
    """Derive the equations of motion of a validated topology by Lagrange's method.

    Parameters
    ----------
    topology : Topology
    simplify : bool
        Expand and collect the mass matrix and forcing (cheap for these models; keeps
        the expressions comparable term by term with hand derivations).

    Raises
    ------
    TopologyError
        Listing every problem of the topology.
    """
    topology.validate()
    q, qd, qdd, u = topology.q, topology.qd, topology.qdd, topology.u
    p = topology.parameter_symbols
    n = len(q)

    T = _kinetic_energy(topology, q, qd)
    V = _potential_energy(topology)
    held: dict = {}
    Q = _generalised_forces(topology, q, qd, held)
    M = sp.Matrix(n, n, lambda i, j: sp.diff(T, qd[i], qd[j]))
    Mqd = M * sp.Matrix(qd)
    gyro = sp.zeros(n, 1)
    if any(M[i, j].free_symbols & set(q) for i in range(n) for j in range(n)):
        dT = _grad(T, q)
        for i in range(n):
            gyro[i] = sum(sp.diff(Mqd[i], q[k]) * qd[k] for k in range(n)) - dT[i]
    dV = _grad(V, q)
    F = sp.Matrix([Q[i] - dV[i] - gyro[i] for i in range(n)])
    if simplify:
        M = M.applyfunc(lambda x: sp.collect(sp.expand(x), list(p)))
        F = F.applyfunc(sp.expand)
    F_held = F
    if held:  # each non-linear law's force, as it is (expanded, a spline's is hundreds of terms)
        F = F.xreplace({s: f for s, (f, _, _) in held.items()})

    # massless nodes cannot slip through (validate checks structure; this checks algebra)
    for i, c in enumerate(topology.coordinates):
        if M[i, i] == 0:
            raise TopologyError(
                topology.name,
                [f"coordinate '{c.name}' has neither mass nor inertance (a massless node)"],
            )

    outputs = list(_automatic_outputs(topology)) + list(topology.outputs)
    names = [o.name for o in outputs]
    clash = sorted({x for x in names if names.count(x) > 1})
    if clash:
        raise TopologyError(
            topology.name,
            [f"output name '{c}' is used more than once (automatic outputs: <element>.load, "
             "<element>.deflection, <element>.velocity, <element>.force)" for c in clash],
        )
    return EquationsOfMotion(
        topology=topology,
        q=q,
        qd=qd,
        qdd=qdd,
        u=u,
        p=p,
        M=sp.ImmutableMatrix(M),
        F=sp.ImmutableMatrix(F),
        T=T,
        V=V,
        outputs=tuple(outputs),
        F_held=sp.ImmutableMatrix(F_held) if held else None,
        held=tuple((s, f, rate, law) for s, (f, rate, law) in held.items()),
    )


def _kinetic_energy(topology: Topology, q, qd):
    """``T``: the bodies' translation and rotation, and each inerter's ``b/2 (d extension/dt)^2``."""
    T = sp.Integer(0)
    for b in topology.bodies:
        T += b.mass * _rate(b.z, q, qd) ** 2 / 2
        for a, inertia in b.rotations:
            T += inertia * _rate(a, q, qd) ** 2 / 2
    for e in topology.elements:
        if isinstance(e, Inerter):
            T += e.inertance * _rate(e.extension, q, qd) ** 2 / 2
    return T


def _potential_energy(topology: Topology):
    """``V``: the springs' and gravity's."""
    V = sp.Integer(0)
    for e in topology.elements:
        if isinstance(e, Spring):
            V += e.potential()
    if topology.gravity is not None:
        for b in topology.bodies:
            if b.weight:
                V += b.mass * topology.gravity.g * b.z
    return V


def _generalised_forces(topology: Topology, q, qd, held: dict) -> list:
    """``Q``: the dampers' (their laws at the extension rate), tyres', forces' and moments'
    generalised forces, by virtual work. A damper whose law is not linear enters as a symbol
    of its force, ``held`` (filled here) mapping it to ``(force, rate, law)``: the
    expansion of the forcing then does not grow with the law (a spline law's expression took
    14 of the full car's 18 s in ``sp.expand``), and :func:`derive` puts it back after."""
    Q = [sp.Integer(0)] * len(q)
    for e in topology.elements:
        if isinstance(e, Damper):
            rate = _rate(e.extension, q, qd)
            f = e.law.force(rate)
            if not isinstance(e.law, LinearDamperLaw):
                sym = sp.Symbol(f"_force_of_{e.name}")
                held[sym] = (f, rate, e.law)
                f = sym
            for i, d in enumerate(_grad(e.extension, q)):
                Q[i] -= f * d
        elif isinstance(e, Tyre):
            f = e.load()
            for i, d in enumerate(_grad(e.point, q)):
                Q[i] += f * d
        elif isinstance(e, BumpStop):  # a tension, as a spring's: it pulls the ends together
            f = e.force()
            for i, d in enumerate(_grad(e.extension, q)):
                Q[i] -= f * d
        elif isinstance(e, Force):
            for i, d in enumerate(_grad(e.at, q)):
                Q[i] += e.value * d
        elif isinstance(e, Moment):
            for i, d in enumerate(_grad(e.angle, q)):
                Q[i] += e.value * d
    return Q


def _automatic_outputs(topology: Topology):
    q, qd, qdd = topology.q, topology.qd, topology.qdd
    for e in topology.elements:
        if isinstance(e, Tyre):
            yield Output(f"{e.name}.load", e.load(), "N", "vertical tyre load (compression positive)")
            yield Output(f"{e.name}.deflection", e.deflection, "m", "tyre deflection (compression positive)")
        elif isinstance(e, Damper):
            v = _rate(e.extension, q, qd)
            yield Output(f"{e.name}.velocity", v, "m/s", "damper extension velocity (rebound positive)")
            yield Output(f"{e.name}.force", e.law.force(v), "N", "damper force (resists extension)")
        elif isinstance(e, Spring):
            if e.angular:
                yield Output(f"{e.name}.deflection", e.extension, "rad", "torsional spring's twist")
                yield Output(f"{e.name}.force", e.force(), "N*m", "torsional spring's torque")
            else:
                yield Output(f"{e.name}.deflection", e.extension, "m", "spring extension from free length")
                yield Output(f"{e.name}.force", e.force(), "N", "spring tension")
        elif isinstance(e, BumpStop):
            yield Output(f"{e.name}.bump_engagement", -sp.sympify(e.extension) - e.bump_gap, "m",
                         "compression past the bump stop's gap (positive: on the stop)")
            if e.rebound_gap is not None:
                yield Output(f"{e.name}.rebound_engagement", e.extension - e.rebound_gap, "m",
                             "extension past the droop stop's gap (positive: on the stop)")
            yield Output(f"{e.name}.force", e.force(), "N", "stop force as a tension (negative: the bump stop "
                                                            "pushes)")
        elif isinstance(e, Inerter):
            acc = _rate(e.extension, q, qd)
            acc2 = sum(sp.diff(acc, s) * v for s, v in zip(q, qd)) + sum(
                sp.diff(e.extension, s) * a for s, a in zip(q, qdd)
            )
            yield Output(f"{e.name}.force", e.inertance * sp.expand(acc2), "N", "inerter force")
