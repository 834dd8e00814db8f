"""A model's dynamics with linear filters of its accelerations appended as states.

An objective that weights a signal in frequency (ISO 2631-1's ``Wk`` on the body's vertical
acceleration) needs the weighted signal at every sample, and a weighting is a filter with
memory: its states must be integrated with the car, by the same step, so that the lap fits,
the compiled sweeps (and their derivatives) and an exported objective all carry it.

Each filter is a cascade of second-order sections ``(n2 s^2 + n1 s + n0) / (s^2 + d1 s + d0)``
driven by a linear combination ``c . qdd`` of the car's accelerations. A section is written
as a second-order equation of one coordinate ``xi`` whose rate is of its input's size
(``w0 = sqrt(d0)``, the section's natural frequency),

    xi'' + d1 xi' + d0 xi = w0 in,        out = (n2 xi'' + n1 xi' + n0 xi) / w0,

so that ``xi`` [m/s], ``xi'`` [m/s^2] and the step's stage increments ``h xi''`` stay within a
few orders of the car's own: the compiled sweeps solve each step's stages to an absolute
residual near rounding (1e-12), which a 100 Hz section scaled to its input (``xi'`` ~ w0 in,
``h xi''`` ~ h w0^2 in) would put below the doubles' resolution.

A section being a second-order equation, the augmented state keeps the car's form
``x = [q; xi; qd; xi']`` (positions, then their rates): the implicit integrators' reduction of
their Newton systems to the velocities, their implicit-function-theorem derivatives and the
generated sweeps apply unchanged. The filters do not act back on the car; at the car's static
equilibrium every ``xi`` is zero. The car's own ``[q; qd]`` is split around the filters'
positions: :meth:`FilteredDynamics.car_state` takes it out of an augmented state and
:meth:`FilteredDynamics.augment` puts it in (``Dynamics`` has both as identities).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from damper_casadi.errors import EmissionError


@dataclass(frozen=True)
class SignalFilter:
    """One filtered signal: the output ``name`` [``unit``] is the acceleration combination
    ``coefficients . qdd`` (one coefficient per coordinate of the car) through the cascade of
    ``sections``, each ``((n2, n1, n0), (1, d1, d0))`` in ``s``, highest power first."""

    name: str
    coefficients: tuple
    sections: tuple
    unit: str = "m/s^2"

    def __post_init__(self) -> None:
        for num, den in self.sections:
            if len(den) != 3 or den[0] != 1.0 or not (den[2] > 0 and den[1] > 0) or len(num) > 3:
                raise EmissionError(f"filter '{self.name}': a section must be (n2 s^2 + n1 s + n0) / "
                                    f"(s^2 + d1 s + d0) with d1, d0 > 0; got {num} / {den}")


@dataclass(frozen=True, eq=False)
class FilteredDynamics:
    """A :class:`~damper_casadi.emit.dynamics.Dynamics` with :class:`SignalFilter` states
    appended (see the module docstring): the same interface (``rhs``, ``outputs``,
    ``rk4_step``, names, ``nx``), the filters' outputs after the car's."""

    base: object
    filters: tuple
    rhs: ca.Function
    outputs: ca.Function
    rk4_step: ca.Function

    @property
    def eom(self):
        return self.base.eom

    @property
    def name(self) -> str:
        return self.base.name

    @property
    def n_car(self) -> int:
        """The car's own coordinates."""
        return self.base.nx // 2

    @property
    def n_filter(self) -> int:
        """The filters' coordinates (one per second-order section)."""
        return sum(len(f.sections) for f in self.filters)

    @property
    def nx(self) -> int:
        return 2 * (self.n_car + self.n_filter)

    @property
    def filter_coordinate_names(self) -> tuple[str, ...]:
        return tuple(f"{f.name}.xi{k + 1}" for f in self.filters for k in range(len(f.sections)))

    @property
    def state_names(self) -> tuple[str, ...]:
        names = self.base.state_names
        n, fq = self.n_car, self.filter_coordinate_names
        return tuple(names[:n]) + fq + tuple(names[n:]) + tuple(f"{s}_dot" for s in fq)

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.base.input_names

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.base.param_names

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(self.base.output_names) + tuple(f.name for f in self.filters)

    @property
    def output_units(self) -> tuple[str, ...]:
        return tuple(self.base.output_units) + tuple(f.unit for f in self.filters)

    def parameter_vector(self, values) -> np.ndarray:
        return self.base.parameter_vector(values)

    def output_index(self, name: str) -> int:
        try:
            return self.output_names.index(name)
        except ValueError:
            raise KeyError(f"model '{self.name}' has no output '{name}'; outputs: "
                           f"{', '.join(self.output_names)}") from None

    def car_indices(self) -> np.ndarray:
        """The car's ``[q; qd]`` entries within the augmented state."""
        n, m = self.n_car, self.n_filter
        return np.concatenate([np.arange(n), np.arange(n + m, 2 * n + m)])

    def car_state(self, x):
        """The car's ``[q; qd]`` of an augmented state (a vector, or samples x states)."""
        x = np.asarray(x, dtype=float)
        return x[..., self.car_indices()]

    def augment(self, x_car):
        """The augmented state of a car state with every filter at rest (NumPy, or a CasADi
        column of the car's states)."""
        n, m = self.n_car, self.n_filter
        if isinstance(x_car, (ca.MX, ca.SX)):
            zeros = type(x_car).zeros(m)
            return ca.vertcat(x_car[:n], zeros, x_car[n:], zeros)
        x_car = np.asarray(x_car, dtype=float).ravel()
        return np.concatenate([x_car[:n], np.zeros(m), x_car[n:], np.zeros(m)])


def _filtered_signals(base, filters, x, u, p):
    """``(xdot, filter outputs)`` of the augmented state ``x`` (SX)."""
    n = base.nx // 2
    m = sum(len(f.sections) for f in filters)
    q, xi, qd, xid = x[:n], x[n:n + m], x[n + m:2 * n + m], x[2 * n + m:]
    f = base.rhs(ca.vertcat(q, qd), u, p)
    qdd = f[n:]
    xidd, outs, k = [], [], 0
    for flt in filters:
        if len(flt.coefficients) != n:
            raise EmissionError(f"filter '{flt.name}': {len(flt.coefficients)} coefficients for {n} coordinates")
        signal = ca.dot(ca.DM(list(flt.coefficients)), qdd)
        for num, den in flt.sections:
            n2, n1, n0 = (0.0,) * (3 - len(num)) + tuple(float(c) for c in num)
            _, d1, d0 = (float(c) for c in den)
            w0 = float(np.sqrt(d0))
            acc = w0 * signal - d1 * xid[k] - d0 * xi[k]
            signal = (n2 * acc + n1 * xid[k] + n0 * xi[k]) / w0
            xidd.append(acc)
            k += 1
        outs.append(signal)
    return ca.vertcat(qd, xid, qdd, *xidd), ca.vertcat(*outs)


@functools.lru_cache(maxsize=32)
def filtered(base, filters: tuple) -> FilteredDynamics:
    """The dynamics ``base`` with ``filters`` (a tuple of :class:`SignalFilter`) appended; one
    object per model and filters, so that the integrators' caches (keyed by the dynamics)
    build each step once."""
    from damper_casadi.emit.dynamics import SX_OPTIONS

    if not filters:
        raise EmissionError("filtered: no filters")
    names = [f.name for f in filters]
    if len(set(names)) != len(names) or set(names) & set(base.output_names):
        raise EmissionError(f"filtered: filter names {names} repeat or clash with the model's outputs")
    n = base.nx // 2
    m = sum(len(f.sections) for f in filters)
    x = ca.SX.sym("x", 2 * (n + m))
    u = ca.SX.sym("u", len(base.input_names))
    p = ca.SX.sym("p", len(base.param_names))
    xdot, w = _filtered_signals(base, filters, x, u, p)
    y_car = base.outputs(ca.vertcat(x[:n], x[n + m:2 * n + m]), u, p)
    rhs = ca.Function("rhs", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], SX_OPTIONS)
    outputs = ca.Function("outputs", [x, u, p], [ca.vertcat(y_car, w)], ["x", "u", "p"], ["y"], SX_OPTIONS)
    h = ca.SX.sym("h")
    k1 = rhs(x, u, p)
    k2 = rhs(x + h / 2 * k1, u, p)
    k3 = rhs(x + h / 2 * k2, u, p)
    k4 = rhs(x + h * k3, u, p)
    step = ca.Function("rk4_step", [x, u, p, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["x", "u", "p", "h"], ["x_next"], SX_OPTIONS)
    return FilteredDynamics(base, tuple(filters), rhs, outputs, step)


def fastest_pole(filters) -> float:
    """The largest pole magnitude [rad/s] of the filters' sections (what limits an explicit step)."""
    top = 0.0
    for f in filters:
        for _, (_, d1, d0) in f.sections:
            top = max(top, float(np.max(np.abs(np.roots([1.0, d1, d0])))))
    return top
