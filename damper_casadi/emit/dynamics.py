"""CasADi functions of a model: mass matrix, forcing, ODE right-hand side, outputs.

The state is ``x = [q; qd]`` in the topology's coordinate order. The mass matrix is kept
unsolved in the expression graph and the right-hand side solves ``M qdd = F``
numerically (``casadi.solve`` on the SX graph), so the functions stay small and can be
generated as C.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import casadi as ca
import numpy as np

from damper_casadi.emit.convert import matrix_to_casadi
from damper_casadi.errors import EmissionError
from damper_casadi.symbolic.lagrange import EquationsOfMotion

#: options of every SX function we build: common-subexpression elimination shares the mass
#: matrix's factorisation and the element terms between RK4 stages (a quarter fewer
#: instructions and about 35 % less time for the 7DOF step in CasADi's virtual machine)
SX_OPTIONS = {"cse": True}


@dataclass(frozen=True)
class Dynamics:
    """Named CasADi functions of one model.

    Attributes
    ----------
    eom : EquationsOfMotion
    mass_matrix : casadi.Function
        ``mass_matrix(q, p) -> M``.
    forcing : casadi.Function
        ``forcing(q, qd, u, p) -> F``.
    rhs : casadi.Function
        ``rhs(x, u, p) -> xdot`` with ``x = [q; qd]``.
    outputs : casadi.Function
        ``outputs(x, u, p) -> y`` in :attr:`output_names` order.
    rk4_step : casadi.Function
        ``rk4_step(x, u, p, h) -> x_next``: one classical Runge-Kutta step of ``h`` seconds
        with the input held constant over the step.
    """

    eom: EquationsOfMotion
    mass_matrix: ca.Function
    forcing: ca.Function
    rhs: ca.Function
    outputs: ca.Function
    rk4_step: ca.Function

    @property
    def name(self) -> str:
        return self.eom.topology.name

    @property
    def state_names(self) -> tuple[str, ...]:
        n = [s.name for s in self.eom.q]
        return tuple(n + [s.name for s in self.eom.qd])

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.eom.u)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.eom.p)

    @property
    def output_names(self) -> tuple[str, ...]:
        return self.eom.output_names

    @property
    def output_units(self) -> tuple[str, ...]:
        return tuple(o.unit for o in self.eom.outputs)

    @property
    def nx(self) -> int:
        return 2 * self.eom.n

    def augment(self, x):
        """The state a fit integrates for the car's state ``x``: ``x`` itself (a
        :class:`~damper_casadi.emit.filtered.FilteredDynamics` appends its filters at rest)."""
        return x

    def car_state(self, x):
        """The car's ``[q; qd]`` of a state: the state itself here."""
        return x

    def parameter_vector(self, values: Mapping) -> np.ndarray:
        """Parameter vector in :attr:`param_names` order from values keyed by name or symbol."""
        return self.eom.parameter_vector(values)

    def output_index(self, name: str) -> int:
        try:
            return self.output_names.index(name)
        except ValueError:
            raise KeyError(
                f"model '{self.name}' has no output '{name}'; outputs: {', '.join(self.output_names)}"
            ) from None


def emit(eom: EquationsOfMotion) -> Dynamics:
    """Emit the CasADi functions of a model's equations of motion."""
    n = eom.n
    name = eom.topology.name
    q = ca.SX.sym("q", n)
    qd = ca.SX.sym("qd", n)
    u = ca.SX.sym("u", len(eom.u))
    p = ca.SX.sym("p", len(eom.p))
    mapping: dict = {}
    for i, s in enumerate(eom.q):
        mapping[s] = q[i]
    for i, s in enumerate(eom.qd):
        mapping[s] = qd[i]
    for i, s in enumerate(eom.u):
        mapping[s] = u[i]
    for i, s in enumerate(eom.p):
        mapping[s] = p[i]
    try:
        M = matrix_to_casadi(eom.M, mapping)
        F = matrix_to_casadi(eom.F, mapping)
    except EmissionError as e:
        raise EmissionError(f"model '{name}': {e}") from None
    qdd = ca.solve(M, F)

    # outputs may use accelerations (inerter forces): substitute the solved qdd
    qdd_sym = ca.SX.sym("qdd", n)
    omap = dict(mapping)
    for i, s in enumerate(eom.qdd):
        omap[s] = qdd_sym[i]
    try:
        y = matrix_to_casadi([o.expr for o in eom.outputs], omap) if eom.outputs else ca.SX.zeros(0, 1)
    except EmissionError as e:
        raise EmissionError(f"model '{name}' outputs: {e}") from None
    if ca.depends_on(y, qdd_sym):
        y = ca.substitute(y, qdd_sym, qdd)

    x = ca.vertcat(q, qd)
    xdot = ca.vertcat(qd, qdd)
    mass_matrix = ca.Function("mass_matrix", [q, p], [M], ["q", "p"], ["M"])
    forcing = ca.Function("forcing", [q, qd, u, p], [F], ["q", "qd", "u", "p"], ["F"])
    rhs = ca.Function("rhs", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], SX_OPTIONS)
    outputs = ca.Function("outputs", [x, u, p], [y], ["x", "u", "p"], ["y"], SX_OPTIONS)

    h = ca.SX.sym("h")
    k1 = rhs(x, u, p)
    k2 = rhs(x + h / 2 * k1, u, p)
    k3 = rhs(x + h / 2 * k2, u, p)
    k4 = rhs(x + h * k3, u, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rk4_step = ca.Function("rk4_step", [x, u, p, h], [x_next], ["x", "u", "p", "h"], ["x_next"], SX_OPTIONS)
    return Dynamics(eom, mass_matrix, forcing, rhs, outputs, rk4_step)
