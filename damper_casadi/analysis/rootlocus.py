"""Root locus by eigenvalue sweep (thesis section 4.6) and damped modal tables.

The thesis varies "the average of the damping rates from each damper" from zero to the
optimum and plots the eigenvalues of the state matrix at each step: the first poles are
the undamped system's, the last the optimum's. Here the gain is

* ``"all"``: the mean damping of all dampers, every damper scaled in proportion (the
  thesis's gain; with all dampers at zero they move together);
* ``"front"`` / ``"rear"``: the dampers of one axle (corner names ending in lf/rf or lr/rr);
* any parameter name (``"c1f"``, ``"kf"``, ``"bf"``, ...): that parameter alone.

Steps are adaptive: an interval in which any pole moves more than ``max_move`` of its own
magnitude is bisected, so the branches are smooth near fast-moving poles and breakaway
points. Branches are tracked from step to step by a minimum-distance assignment, and each
is labelled with the undamped mode its eigenvector projects on most at the first gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from damper_casadi.errors import AnalysisError


@dataclass(frozen=True)
class Pole:
    """One pole ``s`` [1/s] with its damping ratio, natural frequency and mode label."""

    s: complex
    zeta: float
    wn: float
    freq_hz: float
    overshoot_pct: float
    label: str

    @classmethod
    def of(cls, s: complex, label: str) -> "Pole":
        wn = abs(s)
        if abs(s.real) <= 1e-9 * max(wn, 1.0):  # on the imaginary axis, to rounding
            s = complex(0.0, s.imag)
        if abs(s.imag) <= 1e-9 * max(wn, 1.0):  # on the real axis
            s = complex(s.real, 0.0)
        zeta = (0.0 if s.real == 0 else float(-s.real / wn)) if wn > 0 else 1.0
        if 0 <= zeta < 1:
            os_pct = 100.0 * float(np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)))
        else:
            os_pct = 0.0
        return cls(complex(s), zeta, float(wn), float(wn / (2 * np.pi)), os_pct, label)

    def to_dict(self) -> dict:
        return {"real": self.s.real, "imag": self.s.imag, "damping_ratio": self.zeta, "wn_rad_s": self.wn,
                "freq_hz": self.freq_hz, "overshoot_pct": self.overshoot_pct, "label": self.label}


@dataclass(frozen=True)
class RootLocus:
    """Poles along a gain sweep.

    Attributes
    ----------
    gains : ndarray (G,)
        Gain values [unit of the gain, SI].
    poles : ndarray (G, 2n) complex
        Poles at each gain; column ``j`` is one branch followed along the sweep.
    labels : tuple of str
        The undamped mode each branch starts from.
    gain : str
    gain_unit : str
    parameters : tuple of str
        The parameters the gain moves.
    raw_units : bool
        The thesis's raw parameter set: frequencies are not physical.
    """

    model: str
    gains: np.ndarray
    poles: np.ndarray
    labels: tuple
    gain: str
    gain_unit: str
    parameters: tuple
    raw_units: bool = False

    def table(self, index: int = -1) -> list[Pole]:
        """Poles at gain ``gains[index]`` (the last by default), upper half-plane and real axis,
        sorted by natural frequency."""
        out = []
        for s, lab in zip(self.poles[index], self.labels):
            if s.imag >= -1e-9 * max(abs(s), 1.0):
                out.append(Pole.of(complex(s), lab))
        return sorted(out, key=lambda p: (p.wn, p.s.imag))

    def to_dict(self) -> dict:
        return {"model": self.model, "gain": self.gain, "gain_unit": self.gain_unit,
                "parameters": list(self.parameters), "from": float(self.gains[0]), "to": float(self.gains[-1]),
                "steps": int(len(self.gains)), "raw_units": self.raw_units,
                "initial_poles": [p.to_dict() for p in self.table(0)],
                "final_poles": [p.to_dict() for p in self.table(-1)]}

    def __repr__(self) -> str:
        return (f"RootLocus({self.model}: {self.gain} from {float(self.gains[0]):.6g} to {float(self.gains[-1]):.6g} "
                f"{self.gain_unit}, {len(self.gains)} steps, {len(self.labels)} branches)")

    def _repr_html_(self) -> str:
        """The final poles (:meth:`format_table`) as an HTML table (Jupyter)."""
        import html

        g = float(self.gains[-1])
        rows = "".join(f"<tr><td>{p.s.real:.4f} {p.s.imag:+.4f}j</td><td>{p.zeta:.4f}</td><td>{p.overshoot_pct:.2f} %</td>"
                       f"<td>{p.wn:.4f}</td><td>{p.freq_hz:.4f}</td><td>{html.escape(p.label)}</td></tr>"
                       for p in self.table(-1))
        return (f"<p><b>{html.escape(self.model)}</b>: poles at {html.escape(self.gain)} = {g:.6g} "
                f"{html.escape(self.gain_unit)}{' (raw thesis units: not physical)' if self.raw_units else ''}</p>"
                f"<table><tr><th>pole [1/s]</th><th>zeta</th><th>overshoot</th><th>wn [rad/s]</th><th>f [Hz]</th>"
                f"<th>mode</th></tr>{rows}</table>")

    def format_table(self, index: int = -1) -> str:
        g = self.gains[index]
        head = (f"poles at {self.gain} = {g:.6g} {self.gain_unit}"
                + ("  (raw thesis units: not physical)" if self.raw_units else ""))
        lines = [head, f"{'pole [1/s]':>28}  {'zeta':>7}  {'overshoot':>9}  {'wn [rad/s]':>10}  {'f [Hz]':>8}  mode"]
        for p in self.table(index):
            lines.append(f"{p.s.real:>12.4f} {p.s.imag:+12.4f}j  {p.zeta:>7.4f}  {p.overshoot_pct:>8.2f}%  "
                         f"{p.wn:>10.4f}  {p.freq_hz:>8.4f}  {p.label}")
        return "\n".join(lines)

    def plot(self, path=None, ax=None):
        from damper_casadi.analysis.plots import plot_root_locus

        return plot_root_locus(self, path, ax)


# --- gains ------------------------------------------------------------------------------


def damper_slopes(model) -> list[tuple[str, object, tuple[str, ...]]]:
    """``(damper name, its small-signal slope, the parameters that scale it)`` of each damper,
    whatever its law (:func:`~damper_casadi.symbolic.elements.small_signal_slope`): a law whose
    slope at rest is one parameter (a linear ``c``, a knee's ``c1``) moves that parameter, any
    other (an asymmetric or multi-knee law, a spline's forces, a slope shared by an expression of
    several parameters) moves every parameter that scales its force."""
    from damper_casadi.symbolic.elements import Damper, scaling_parameters, small_signal_slope

    out = []
    for e in model.topology.elements:
        if isinstance(e, Damper):
            slope = small_signal_slope(e.law)
            syms = sorted(x.name for x in slope.free_symbols)
            moved = tuple(syms) if len(syms) == 1 else scaling_parameters(e.law)
            if not moved:
                raise AnalysisError(f"damper '{e.name}': its slope at rest, {slope}, has no parameter to sweep")
            out.append((e.name, slope, moved))
    return out


def damping_parameters(model) -> list[tuple[str, str]]:
    """``(damper name, parameter name)`` of each damper whose slope at rest is one parameter
    (the others: :func:`damper_slopes`)."""
    return [(d, moved[0]) for d, _, moved in damper_slopes(model) if len(moved) == 1]


def _slope_value(expr, vals: dict) -> float:
    """A slope expression's value at parameter values [SI]."""
    return float(expr.subs({x: vals[x.name] for x in expr.free_symbols}))


def rate_parameters(model) -> set[str]:
    """Parameters of damper laws and inerters: their forces vanish at rest, so changing them
    leaves the static equilibrium where it is."""
    from damper_casadi.symbolic.elements import Damper, Inerter

    out = set()
    for e in model.topology.elements:
        if isinstance(e, Damper):
            for expr in e.law.parameters:
                out |= {s.name for s in expr.free_symbols}
        elif isinstance(e, Inerter):
            out |= {s.name for s in e.inertance.free_symbols}
    return out


def _axle_of(damper: str) -> str | None:
    tail = damper.rsplit("_", 1)[-1]
    return {"lf": "front", "rf": "front", "lr": "rear", "rr": "rear"}.get(tail)


def gain_parameters(model, gain: str) -> tuple[list[str], list, str]:
    """The parameters a gain moves, the slopes (expressions) whose mean is its value, and its unit."""
    import sympy as sp

    names = model.dynamics.param_names
    if gain in ("all", "front", "rear"):
        dp = damper_slopes(model)
        if not dp:
            raise AnalysisError(f"model '{model.name}' has no dampers to sweep")
        if gain != "all":
            dp = [d for d in dp if _axle_of(d[0]) == gain]
            if not dp:
                raise AnalysisError(f"model '{model.name}' has no {gain} dampers (dampers: "
                                    f"{', '.join(d for d, _, _ in damper_slopes(model))}); use --gain all")
        return sorted({p for _, _, moved in dp for p in moved}), [slope for _, slope, _ in dp], "N*s/m"
    if gain not in names:
        raise AnalysisError(f"unknown gain '{gain}' for model '{model.name}'; use all, front, rear or a parameter: "
                            f"{', '.join(names)}")
    spec = model.specs.get(gain)
    return [gain], [sp.Symbol(gain)], spec.si_unit if spec and spec.kind != "unspecified" else ""


# --- sweep ------------------------------------------------------------------------------


def _track(prev: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``new`` reordered to follow ``prev`` branch by branch (minimum total distance)."""
    cost = np.abs(prev[:, None] - new[None, :])
    _, col = scipy.optimize.linear_sum_assignment(cost)
    return new[col]


def root_locus(model, gain: str = "all", to: float | None = None, start: float = 0.0, values: dict | None = None,
               points: int = 101, max_move: float = 0.02, max_points: int = 4000) -> RootLocus:
    """Sweep ``gain`` from ``start`` to ``to`` (its current value by default) and track the poles.

    Parameters
    ----------
    model : damper_casadi.catalog.Model
    gain : str
        ``"all"``, ``"front"``, ``"rear"`` or a parameter name (see the module docstring).
    to, start : float
        Ends of the sweep [SI unit of the gain].
    values : dict, optional
        Parameter values replacing the set's (e.g. a fitted optimum).
    points : int
        Initial uniform steps; refined adaptively up to ``max_points``.
    max_move : float
        Largest move of any pole between steps, relative to its magnitude.
    """
    from damper_casadi.analysis.linear import jacobian_function
    from damper_casadi.simulate import initial_state

    dyn = model.dynamics
    vals = dict(model.values)
    vals.update(values or {})
    moved, slopes, unit = gain_parameters(model, gain)
    base = {k: float(vals[k]) for k in moved}
    g_base = float(np.mean([_slope_value(x, vals) for x in slopes]))
    if to is None:
        to = g_base
    to = float(to)
    if not np.isfinite(to) or to <= start:
        raise AnalysisError(f"root locus of {gain}: the sweep must end above its start ({start:g}), got to = {to:g}"
                            + (" (the model's current value is 0: give --to)" if g_base == 0 else ""))
    jac = jacobian_function(model)
    nu = len(dyn.input_names)
    moves_equilibrium = not set(moved) <= rate_parameters(model)
    x0_fixed = initial_state(model, vals)

    def values_at(g: float) -> dict:
        v = dict(vals)
        for k in moved:
            v[k] = base[k] * g / g_base if g_base != 0 else g
        return v

    if g_base != 0:  # the moved parameters scale every slope: the gain is their mean, as promised
        probe = values_at(0.5 * g_base)
        got = float(np.mean([_slope_value(x, probe) for x in slopes]))
        if not abs(got - 0.5 * g_base) <= 1e-9 * abs(g_base):
            raise AnalysisError(f"root locus of {gain}: scaling {', '.join(moved)} does not scale the dampers' "
                                f"slopes at rest ({got:g} at half of {g_base:g}); sweep one parameter instead "
                                f"(--gain NAME)")

    def A_at(g: float) -> np.ndarray:
        v = values_at(g)
        x0 = initial_state(model, v) if moves_equilibrium else x0_fixed
        return np.array(jac(x0, np.zeros(nu), dyn.parameter_vector(v))[0])

    def eig(g):
        w = np.linalg.eigvals(A_at(g))
        if not np.all(np.isfinite(w)):
            raise AnalysisError(f"root locus of {gain}: eigenvalues not finite at {g:g} {unit}")
        return w

    gains = list(np.linspace(start, to, max(points, 2)))
    poles = [eig(g) for g in gains]
    for k in range(1, len(poles)):
        poles[k] = _track(poles[k - 1], poles[k])
    # adaptive refinement: bisect intervals where a pole moves too far
    changed = True
    while changed and len(gains) < max_points:
        changed = False
        new_g, new_p = [gains[0]], [poles[0]]
        for k in range(1, len(gains)):
            a, b = poles[k - 1], poles[k]
            scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-6 * np.max(np.abs(b)) + 1e-12)
            if np.max(np.abs(b - a) / scale) > max_move and len(gains) + len(new_g) - k < max_points:
                gm = 0.5 * (gains[k - 1] + gains[k])
                pm = _track(a, eig(gm))
                new_g.append(gm)
                new_p.append(pm)
                changed = True
            new_g.append(gains[k])
            new_p.append(_track(new_p[-1], b) if changed else b)
        gains, poles = new_g, new_p
    P = np.array(poles)
    labels = _branch_labels(model, values_at(gains[0]), A_at(gains[0]), P[0])
    return RootLocus(model.name, np.array(gains), P, labels, gain, unit, tuple(moved),
                     raw_units=not model.parameters.is_si)


def _branch_labels(model, v0, A0, p0) -> tuple:
    """Label each branch by the undamped mode (at the first gain's parameters ``v0``) its
    eigenvector's position part projects on most."""
    from damper_casadi.analysis.linear import linearise
    from damper_casadi.analysis.modes import modal_analysis

    lm = linearise(model, v0)
    modes = modal_analysis(lm.M, lm.K, model.topology.coordinates, raw_units=not model.parameters.is_si)
    Phi = modes.shapes
    w, V = np.linalg.eig(A0)
    n = len(model.topology.coordinates)
    labels = []
    for s in p0:
        j = int(np.argmin(np.abs(w - s)))
        vq = V[:n, j]
        a = np.abs(np.linalg.solve(Phi, vq))
        labels.append(modes.modes[int(np.argmax(a))].label)
    return tuple(labels)


def damped_modes(model, values: dict | None = None) -> list[Pole]:
    """Poles of the damped model at ``values`` with the undamped mode each comes from
    (followed by a root locus of all dampers from zero to their values)."""
    return root_locus(model, "all", values=values).table(-1)
