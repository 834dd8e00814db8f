"""Ride terms: road holding (RMS dynamic tyre load), comfort (RMS body acceleration at a point)
and suspension travel (RMS or smooth peak of each spring's deflection from static)."""

from __future__ import annotations

import math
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
                         "RMS dynamic tyre load", "N",
                         residuals=lambda ctx: [(ctx.output(f"{t}.load") - ctx.d[j]) / math.sqrt(nt)
                                                for j, t in enumerate(tyres)])


@register
@dataclass(frozen=True)
class Comfort(Term):
    """RMS vertical acceleration [m/s^2] of the body at a point, least squares; with
    ``weighting = "wk"`` (or ``"wd"``) ISO 2631-1's frequency-weighted RMS ``a_w``.

    ``point = "cg"`` (the heave coordinate's acceleration), or ``x`` forward and ``y`` to
    the left of the CG [m], with the bundled cars' convention (a body point is at
    ``Z + y*roll - x*pitch``: the driver's seat of the FSAE car is about ``x = 0.1 m``).
    ``coordinate = NAME`` takes one coordinate's acceleration.

    ``weighting``: ``"none"`` (default, the unweighted acceleration), ``"wk"`` (vertical,
    seated) or ``"wd"`` (horizontal). A weighting is a filter with memory: its states
    (:mod:`damper_casadi.emit.filtered`) are integrated with the car by the fit's own step, so
    the lap fit, its compiled sweeps and an exported objective all carry it; the label says it
    (``comfort [Wk]``).
    """

    kind: ClassVar[str] = "comfort"
    unit: ClassVar[str] = "m/s^2"
    point: str = "cg"
    x: float = 0.0
    y: float = 0.0
    coordinate: str | None = None
    weighting: str = "none"

    def __post_init__(self) -> None:
        super().__post_init__()
        from damper_casadi.analysis.iso2631 import check_weighting
        from damper_casadi.errors import AnalysisError

        try:
            key = check_weighting(self.weighting, f"objective term '{self.kind}': weighting")
        except AnalysisError as e:
            raise ObjectiveError(str(e)) from None
        object.__setattr__(self, "weighting", key or "none")

    @property
    def weighted(self) -> str | None:
        """The weighting's key (``"wk"``, ``"wd"``), None when unweighted."""
        return None if self.weighting == "none" else self.weighting

    @property
    def tag(self) -> str:
        """`` [Wk]`` for a weighted term, else empty."""
        w = self.weighted
        return f" [{w[0].upper()}{w[1:]}]" if w else ""

    @property
    def label(self) -> str:
        return f"{self.kind}{self.tag}"

    @property
    def where(self) -> str:
        return self.coordinate or ("CG" if not (self.x or self.y) else f"x={self.x:g} m, y={self.y:g} m")

    def coefficients(self, model) -> np.ndarray:
        coords = model.topology.coordinates
        c = np.zeros(len(coords))
        if self.coordinate is not None:
            names = [q.name for q in coords]
            if self.coordinate not in names:
                raise ObjectiveError(f"objective term '{self.kind}': no coordinate '{self.coordinate}'; coordinates: "
                                     f"{', '.join(names)}")
            c[names.index(self.coordinate)] = 1.0
            return c
        if self.point != "cg":
            raise ObjectiveError(f"objective term '{self.kind}': point = {self.point!r}; allowed: 'cg' (with x, y "
                                 f"offsets), or give coordinate = NAME")
        roles = [q.role for q in coords]
        if roles.count("heave") != 1:
            raise ObjectiveError(f"objective term '{self.kind}' needs one heave coordinate in model '{model.name}' "
                                 f"(has {roles.count('heave')}); give coordinate = NAME")
        c[roles.index("heave")] = 1.0
        for role, arm in (("roll", self.y), ("pitch", -self.x)):
            if arm:
                if role not in roles:
                    raise ObjectiveError(f"objective term '{self.kind}': an offset needs a {role} coordinate, which "
                                         f"model '{model.name}' lacks")
                c[roles.index(role)] = arm
        return c

    def filter_name(self) -> str:
        """The weighted signal's output name: ``a_w.wk.cg``, ``a_w.wk.x0.1_y0``, ``a_w.wk.<coordinate>``."""
        where = self.coordinate or ("cg" if not (self.x or self.y) else f"x{self.x:g}_y{self.y:g}")
        return f"a_w.{self.weighting}.{where}"

    def filters(self, model) -> tuple:
        if not self.weighted:
            return ()
        from damper_casadi.analysis.iso2631 import weighting_sections
        from damper_casadi.emit.filtered import SignalFilter

        sections = tuple((tuple(float(v) for v in n), tuple(float(v) for v in d))
                         for n, d in weighting_sections(self.weighting))
        return (SignalFilter(self.filter_name(), tuple(float(v) for v in self.coefficients(model)), sections),)

    @property
    def signal_label(self) -> str:
        """What the term's per-sample signal is, as its plot names it."""
        weighted = f"ISO 2631-1 {self.tag.strip(' []')}-weighted " if self.weighted else ""
        return f"{weighted}body acceleration ({self.where})"

    def signal(self, ctx, coef):
        """The (weighted) acceleration at one sample."""
        if self.weighted:
            return ctx.output(self.filter_name())
        return ca.dot(ca.DM(coef), ctx.accelerations())

    def bind(self, problem) -> BoundTerm:
        coef = self.coefficients(problem.model)

        def contributions(ctx):
            a = self.signal(ctx, coef)
            return a * a, a

        return BoundTerm(self, self.label, "m/s^2", +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0] / n), self.signal_label, "m/s^2",
                         residuals=lambda ctx: [self.signal(ctx, coef)])


@register
@dataclass(frozen=True)
class VibrationDose(Comfort):
    """ISO 2631-1's vibration dose value ``VDV = (sum a_w^4 dt)^(1/4)`` [m/s^1.75] of the body's
    weighted acceleration at a point over the lap's counted samples: the measure for shocks
    (a kerb, a bump), where the fourth power lets the peaks count more than an RMS does.

    The point and the weighting as :class:`Comfort`; the weighting defaults to ``"wk"``
    (``"none"`` takes the unweighted acceleration). Minimised as it is (not a sum of squares).
    """

    kind: ClassVar[str] = "vdv"
    unit: ClassVar[str] = "m/s^1.75"
    weighting: str = "wk"

    def bind(self, problem) -> BoundTerm:
        coef = self.coefficients(problem.model)
        dt = problem.fit_inputs()[0].dt

        def contributions(ctx):
            a = self.signal(ctx, coef)
            a2 = a * a
            return a2 * a2, a

        return BoundTerm(self, self.label, self.unit, +1, False, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: (S[0] * dt) ** 0.25, self.signal_label, "m/s^2")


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
        residuals = None
        if self.measure == "rms":
            def residuals(ctx):
                return [(ctx.output(o) - ctx.d[j]) / math.sqrt(ns) for j, o in enumerate(outs)]
        return BoundTerm(self, self.label, "m", +1, self.measure == "rms", data, contributions, value,
                         "travel from static", "m", residuals=residuals)
