"""Ride terms: road holding (RMS dynamic tyre load), comfort (RMS body acceleration at a point)
and suspension travel (RMS or smooth peak of each spring's deflection from static)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from damper_casadi.fit.objectives.base import (
    BoundTerm,
    ObjectiveError,
    Term,
    _need_outputs,
    _rate_only,
    _static,
    register,
)

# --- road holding, comfort, travel ---------------------------------------------------------


@register
@dataclass(frozen=True)
class RoadHolding(Term):
    """RMS dynamic tyre load [N] over the tyres and samples: each tyre's load minus the
    quasi-static load that the lap's accelerations alone would give (the static
    equilibrium's load plus its linear response to the acceleration inputs), least squares.

    Parameters
    ----------
    tyres : tuple of str, optional
        Tyre elements (default: all).
    """

    kind: ClassVar[str] = "road_holding"
    static_reference: ClassVar[bool] = True
    unit: ClassVar[str] = "N"
    tyres: tuple | None = None

    @property
    def label(self) -> str:
        """``road holding``: the name it is reported (and bounded, and read back) by."""
        return "road holding"

    def tyre_names(self, model) -> list[str]:
        from damper_casadi.symbolic import Tyre

        names = [e.name for e in model.topology.elements if isinstance(e, Tyre)]
        if self.tyres is None:
            if not names:
                raise ObjectiveError(f"objective term 'road_holding': model '{model.name}' has no tyres")
            return names
        bad = [t for t in self.tyres if t not in names]
        if bad:
            raise ObjectiveError(f"objective term 'road_holding': no tyre(s) {', '.join(bad)}; tyres: "
                                 f"{', '.join(names)}")
        return list(self.tyres)

    def quasi_static_loads(self, problem) -> np.ndarray:
        """(n_tyres, n_samples) loads [N] the lap's accelerations alone would give."""
        from damper_casadi.inputs.inputmap import resolve_sources
        from damper_casadi.simulate import drive_inputs

        model = problem.model
        dyn = model.dynamics
        tyres = self.tyre_names(model)
        vals = problem.start_values()
        p = dyn.parameter_vector(vals)
        nu = len(dyn.input_names)
        idx = [dyn.output_index(f"{t}.load") for t in tyres]
        sources = resolve_sources(model.topology.inputs, problem.inputs, model.name)
        acc = [n for n, s in sources.items() if s.kind == "lap" and s.key in ("ay", "ax", "az")]

        def loads(inputs):
            q = model.eom.static_equilibrium(vals, inputs=inputs)
            u = np.zeros(nu)
            for k, v in inputs.items():
                u[dyn.input_names.index(k)] = v
            x = np.concatenate([q, np.zeros_like(q)])
            return np.array(dyn.outputs(x, u, p)).ravel()[idx]

        f0 = loads({})
        lap, roads = problem.fit_inputs()
        U = drive_inputs(model, lap, roads, problem.inputs)
        out = np.tile(f0[:, None], (1, U.shape[0]))
        for name in acc:  # the equilibrium's response to each acceleration (central difference)
            step = 1.0
            g = (loads({name: step}) - loads({name: -step})) / (2 * step)
            out += np.outer(g, U[:, dyn.input_names.index(name)])
        return out

    def bind(self, problem) -> BoundTerm:
        tyres = self.tyre_names(problem.model)
        _need_outputs(problem, [f"{t}.load" for t in tyres], self.kind)
        _rate_only(problem, self.kind, "the quasi-static tyre loads")
        qs = self.quasi_static_loads(problem)
        nt = len(tyres)

        def contributions(ctx):
            r = [ctx.output(f"{t}.load") - ctx.d[j] for j, t in enumerate(tyres)]
            c = sum(x * x for x in r) / nt
            return c, ca.sqrt(c)

        return BoundTerm(self, self.label, "N", +1, True, qs, contributions, lambda S, n, m: m.sqrt(S[0] / n),
                         "RMS dynamic tyre load", "N")


@register
@dataclass(frozen=True)
class Comfort(Term):
    """RMS vertical acceleration [m/s^2] of the body at a point, least squares.

    ``point = "cg"`` (the heave coordinate's acceleration), or ``x`` forward and ``y`` to
    the left of the CG [m], with the bundled cars' convention (a body point is at
    ``Z + y*roll - x*pitch``: the driver's seat of the FSAE car is about ``x = 0.1 m``).
    ``coordinate = NAME`` takes one coordinate's acceleration. (The ISO 2631-1 ``Wk``
    frequency weighting is not applied: the value is the unweighted acceleration.)
    """

    kind: ClassVar[str] = "comfort"
    unit: ClassVar[str] = "m/s^2"
    point: str = "cg"
    x: float = 0.0
    y: float = 0.0
    coordinate: str | None = None

    def coefficients(self, model) -> np.ndarray:
        coords = model.topology.coordinates
        c = np.zeros(len(coords))
        if self.coordinate is not None:
            names = [q.name for q in coords]
            if self.coordinate not in names:
                raise ObjectiveError(f"objective term 'comfort': no coordinate '{self.coordinate}'; coordinates: "
                                     f"{', '.join(names)}")
            c[names.index(self.coordinate)] = 1.0
            return c
        if self.point != "cg":
            raise ObjectiveError(f"objective term 'comfort': point = {self.point!r}; allowed: 'cg' (with x, y "
                                 f"offsets), or give coordinate = NAME")
        roles = [q.role for q in coords]
        if roles.count("heave") != 1:
            raise ObjectiveError(f"objective term 'comfort' needs one heave coordinate in model '{model.name}' "
                                 f"(has {roles.count('heave')}); give coordinate = NAME")
        c[roles.index("heave")] = 1.0
        for role, arm in (("roll", self.y), ("pitch", -self.x)):
            if arm:
                if role not in roles:
                    raise ObjectiveError(f"objective term 'comfort': an offset needs a {role} coordinate, which "
                                         f"model '{model.name}' lacks")
                c[roles.index(role)] = arm
        return c

    def bind(self, problem) -> BoundTerm:
        coef = self.coefficients(problem.model)

        def contributions(ctx):
            a = ca.dot(ca.DM(coef), ctx.accelerations())
            return a * a, a

        where = self.coordinate or ("CG" if not (self.x or self.y) else f"x={self.x:g} m, y={self.y:g} m")
        return BoundTerm(self, self.label, "m/s^2", +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0] / n), f"body acceleration ({where})", "m/s^2")


@register
@dataclass(frozen=True)
class Travel(Term):
    """Suspension travel from static [m] of every spring (or ``springs``): RMS (least
    squares) or a smooth peak, the 16-norm ``(mean (s/1 m)^16)^(1/16)``, which lies within
    a few percent of the true peak on a lap's worth of samples and is differentiable."""

    kind: ClassVar[str] = "travel"
    static_reference: ClassVar[bool] = True
    unit: ClassVar[str] = "m"
    measure: str = "rms"
    springs: tuple | None = None
    P: ClassVar[int] = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.measure not in ("rms", "peak"):
            raise ObjectiveError(f"objective term 'travel': measure = {self.measure!r}; allowed: rms, peak")

    @property
    def label(self) -> str:
        return f"travel ({self.measure})"

    def bind(self, problem) -> BoundTerm:
        from damper_casadi.symbolic import Spring

        names = [e.name for e in problem.model.topology.elements if isinstance(e, Spring)]
        if self.springs is not None:
            bad = [s for s in self.springs if s not in names]
            if bad:
                raise ObjectiveError(f"objective term 'travel': no spring(s) {', '.join(bad)}; springs: "
                                     f"{', '.join(names)}")
            names = list(self.springs)
        if not names:
            raise ObjectiveError(f"objective term 'travel': model '{problem.model.name}' has no springs")
        outs = [f"{s}.deflection" for s in names]
        _need_outputs(problem, outs, self.kind)
        _rate_only(problem, self.kind, "travel")
        _, y0 = _static(problem)
        dyn = problem.model.dynamics
        static = np.array([y0[dyn.output_index(o)] for o in outs])
        data = np.tile(static[:, None], (1, problem.n_samples))
        ns = len(outs)
        P = self.P

        def contributions(ctx):
            s = [ctx.output(o) - ctx.d[j] for j, o in enumerate(outs)]
            if self.measure == "rms":
                c = sum(v * v for v in s) / ns
                return c, ca.sqrt(c)
            c = sum(v ** P for v in s) / ns
            return c, c ** (1.0 / P)

        if self.measure == "rms":
            value = lambda S, n, m: m.sqrt(S[0] / n)  # noqa: E731
        else:
            value = lambda S, n, m: (S[0] / n) ** (1.0 / P)  # noqa: E731
        return BoundTerm(self, self.label, "m", +1, self.measure == "rms", data, contributions, value,
                         "travel from static", "m")
