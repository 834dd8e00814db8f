"""Objective terms: what a fit measures, evaluated at every sample inside the NLP.

A term is a frozen dataclass registered by its ``kind``. Bound to a problem
(:meth:`Term.bind`) it gives, at every sample ``i`` of the lap, a small vector of smooth
contributions ``c_i(x_i, u_i, p, d_i)`` of the state, the inputs, the parameters and
per-sample data ``d_i`` that the term prepares from the lap (demand weights, quasi-static
loads); the sums ``S = sum_i c_i`` give the term's value (``sqrt(S)``, ``sqrt(S/N)``,
``S/sum w``). CasADi differentiates through all of it, so the gradient is exact.

Kinds (problem files: ``[objective] kind = "grip"``, or
``terms = [{ kind = "grip", weight = 1.0 }, { kind = "comfort", weight = 0.2 }]``):

``load_transfer``
    the thesis's objective, ``||dW|| = sqrt(sum dW_i^2)`` [N] (Eq. 4.11), least squares.
``sum_of_squares`` (``output = NAME``)
    ``sqrt(sum y_i^2)`` of any model output, least squares (``[objective] output = NAME``).
``axle_load_transfer`` (``axle = "both" | "front" | "rear"``)
    the same on the model's ``dW_front`` and ``dW_rear`` outputs [N].
``grip``
    the lateral grip capacity [g], maximised: see :class:`Grip`.
``road_holding``
    RMS dynamic tyre load [N]: each tyre's load minus the quasi-static load that the lap's
    accelerations alone would give, least squares.
``comfort``
    RMS vertical acceleration of the body at a point (``point = "cg"``, or ``x``/``y`` from
    the CG) [m/s^2], least squares.
``travel`` (``measure = "rms" | "peak"``)
    RMS (least squares) or smooth peak (a 16-norm) of every spring's deflection from
    static [m].
:class:`CallableTerm` (Python only)
    your own function of named outputs.

Combining terms: one term alone is minimised in its own form (a least-squares term as
``S``, the thesis's ``sum dW^2``, so its optimum is exactly the thesis's); several are
combined as ``J = sum_t w_t s_t v_t / |v_t(start)|`` with ``s_t = +1`` for a term to
minimise and ``-1`` for one to maximise: each term's natural scale is its own value at the
problem's start, so equal weights mean that a 1 % improvement of either counts the same.

Terms whose data depend on the static equilibrium (grip's axle shares, road holding's
quasi-static loads, travel's static deflections) prepare it at the problem's start values
and refuse free parameters that would move it (anything but damper-law parameters and
inertances), rather than silently measuring against a stale reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar

import casadi as ca
import numpy as np

from damper_casadi.errors import DamperCasadiError

#: kind -> Term class
TERM_KINDS: dict[str, type] = {}


class ObjectiveError(DamperCasadiError):
    """An objective term cannot be built for this problem, or its description is wrong."""


def register(cls):
    """Class decorator: make a Term subclass available by its ``kind``."""
    TERM_KINDS[cls.kind] = cls
    return cls


@dataclass
class SampleContext:
    """What a term's per-sample expression may use (CasADi SX)."""

    x: ca.SX
    u: ca.SX
    p: ca.SX
    d: ca.SX  # this term's data rows at the sample
    model: object

    def output(self, name: str) -> ca.SX:
        dyn = self.model.dynamics
        return dyn.outputs(self.x, self.u, self.p)[dyn.output_index(name)]

    def accelerations(self) -> ca.SX:
        n = self.model.dynamics.nx // 2
        return self.model.dynamics.rhs(self.x, self.u, self.p)[n:]

    def input(self, name: str) -> ca.SX:
        return self.u[list(self.model.dynamics.input_names).index(name)]


@dataclass
class BoundTerm:
    """A term prepared for one problem: per-sample data and expressions, and how the sums
    become the term's value.

    Attributes
    ----------
    label : str
    unit : str
    sense : int
        +1 to minimise, -1 to maximise.
    least_squares : bool
        The value is ``sqrt`` of a sum of squares: alone it is minimised as that sum.
    data : array (nd, n_samples)
    contributions : callable(SampleContext) -> (c, signal)
        ``c`` the per-sample contributions (SX vector), ``signal`` one SX scalar to plot.
    value : callable(S, n_samples, m) -> value
        ``m`` is ``numpy`` or ``casadi``.
    signal_label, signal_unit : str
    """

    term: "Term"
    label: str
    unit: str
    sense: int
    least_squares: bool
    data: np.ndarray
    contributions: Callable
    value: Callable
    signal_label: str = ""
    signal_unit: str = ""

    def nlp_form(self, v):
        """The quantity minimised when this term is the only one."""
        if self.least_squares:
            return v * v
        return self.sense * v


@dataclass(frozen=True)
class Term:
    """Base class of objective terms (see the module docstring).

    Parameters
    ----------
    weight : float
        Its weight in a sum of terms (positive).
    """

    kind: ClassVar[str] = ""
    unit: ClassVar[str] = ""
    sense: ClassVar[str] = "min"
    weight: float = 1.0

    def __post_init__(self) -> None:
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise ObjectiveError(f"objective term '{self.kind}': weight = {w!r} must be a positive finite number")

    @property
    def label(self) -> str:
        return self.kind

    def bind(self, problem) -> BoundTerm:  # pragma: no cover - abstract
        raise NotImplementedError


def _need_outputs(problem, names, term: str) -> None:
    have = problem.model.dynamics.output_names
    missing = [n for n in names if n not in have]
    if missing:
        raise ObjectiveError(
            f"objective term '{term}' needs output(s) {', '.join(missing)}, which model '{problem.model.name}' "
            f"does not have; outputs: {', '.join(have)}"
        )


def _rate_only(problem, term: str, what: str) -> None:
    """Refuse free parameters that move the static equilibrium this term measures against."""
    from damper_casadi.analysis.rootlocus import rate_parameters

    rate = rate_parameters(problem.model)
    moving = [f.name for f in problem.free if f.name not in rate]
    if moving:
        raise ObjectiveError(
            f"objective term '{term}' measures {what} from the static equilibrium at the start values, which "
            f"free parameter(s) {', '.join(moving)} would move; free only damper-law parameters and inertances "
            f"with this term"
        )


def _static(problem):
    """(state, outputs) at static equilibrium with zero inputs, at the problem's start values."""
    from damper_casadi.simulate import initial_state

    model = problem.model
    vals = problem.start_values()
    x0 = initial_state(model, vals)
    dyn = model.dynamics
    y0 = np.array(dyn.outputs(x0, np.zeros(len(dyn.input_names)), dyn.parameter_vector(vals))).ravel()
    return x0, y0


# --- least-squares terms on outputs -------------------------------------------------------


@register
@dataclass(frozen=True)
class SumOfSquares(Term):
    """``sqrt(sum_i y_i^2)`` of model output ``output`` (least squares)."""

    kind: ClassVar[str] = "sum_of_squares"
    output: str = "dW"

    @property
    def label(self) -> str:
        return f"||{self.output}||"

    def bind(self, problem) -> BoundTerm:
        _need_outputs(problem, [self.output], self.kind)
        dyn = problem.model.dynamics
        unit = dyn.output_units[dyn.output_index(self.output)]

        def contributions(ctx):
            y = ctx.output(self.output)
            return y * y, y

        return BoundTerm(self, self.label, unit, +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0]), self.output, unit)


@register
@dataclass(frozen=True)
class LoadTransfer(SumOfSquares):
    """The thesis's objective: the weight-transfer norm ``||dW||`` [N] (Eq. 4.11)."""

    kind: ClassVar[str] = "load_transfer"
    unit: ClassVar[str] = "N"
    output: str = "dW"

    @property
    def label(self) -> str:
        return "||dW||"


@register
@dataclass(frozen=True)
class AxleLoadTransfer(Term):
    """Front and rear lateral load transfers separately: ``sqrt(sum dWf^2 + dWr^2)`` [N]
    (``axle = "both"``), or one axle's (least squares). Needs outputs ``dW_front`` and
    ``dW_rear``."""

    kind: ClassVar[str] = "axle_load_transfer"
    unit: ClassVar[str] = "N"
    axle: str = "both"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.axle not in ("both", "front", "rear"):
            raise ObjectiveError(f"objective term 'axle_load_transfer': axle = {self.axle!r}; allowed: both, front, "
                                 f"rear")

    @property
    def label(self) -> str:
        return "axle load transfer" + ("" if self.axle == "both" else f" ({self.axle})")

    def bind(self, problem) -> BoundTerm:
        names = {"both": ["dW_front", "dW_rear"], "front": ["dW_front"], "rear": ["dW_rear"]}[self.axle]
        _need_outputs(problem, names, self.kind)

        def contributions(ctx):
            ys = [ctx.output(n) for n in names]
            return sum(y * y for y in ys), ca.sqrt(sum(y * y for y in ys))

        return BoundTerm(self, self.label, "N", +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0]), "|dW_axle|", "N")


# --- grip ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TyrePeak:
    """The peak lateral force of a tyre [N] as a smooth function of its vertical load [N]."""

    name: str
    kind: str  # "pacejka94" or "mf52"
    coefficients: tuple
    source: str = ""

    def peak(self, fz, m=np):
        """Peak lateral force [N] at load ``fz`` [N] (in the direction of positive slip)."""
        if self.kind == "pacejka94":
            a = self.coefficients
            Z = -fz / 1000.0  # the thesis's code: load in kN, taken negative
            D = (a[1] * Z + a[2]) * Z  # zero camber
            Sv = a[11] * Z + a[12]
            return -(D + Sv)
        c = dict(self.coefficients)
        fz0 = c["FNOMIN"] * c.get("LFZO", 1.0)
        dfz = (fz - fz0) / fz0
        muy = (c["PDY1"] + c.get("PDY2", 0.0) * dfz) * c.get("LMUY", 1.0)
        svy = fz * (c.get("PVY1", 0.0) + c.get("PVY2", 0.0) * dfz) * c.get("LVY", 1.0) * c.get("LMUY", 1.0)
        return muy * fz + svy


def bundled_tyres() -> dict[str, TyrePeak]:
    from damper_casadi.nlp.tire import GOODYEAR_20x6_5_13, GOODYEAR_20x8_0_13

    return {
        "goodyear_20x6.5-13": TyrePeak("goodyear_20x6.5-13", "pacejka94", GOODYEAR_20x6_5_13,
                                       "thesis Appendix A, front"),
        "goodyear_20x8.0-13": TyrePeak("goodyear_20x8.0-13", "pacejka94", GOODYEAR_20x8_0_13,
                                       "thesis Appendix A, rear"),
    }


def tyre_model(ref: str, relative_to: Path | None = None) -> TyrePeak:
    """A bundled tyre by name, or a Magic Formula 5.2 ``.tir`` file by path."""
    tyres = bundled_tyres()
    if ref in tyres:
        return tyres[ref]
    p = Path(ref)
    if not p.is_absolute() and relative_to is not None:
        p = relative_to / p
    if p.suffix.lower() != ".tir":
        raise ObjectiveError(f"tyre {ref!r}: neither a bundled tyre ({', '.join(tyres)}) nor a .tir file")
    from damper_casadi.inputs.tir import read_tir

    c = read_tir(p)
    return TyrePeak(p.stem, "mf52", tuple(sorted(c.items())), str(p))


def smooth_min(a, b, eps, m=np):
    """``(a + b)/2 - sqrt(((a - b)/2)^2 + eps^2)``: below min(a, b) by at most ``eps``."""
    return 0.5 * (a + b) - m.sqrt(0.25 * (a - b) ** 2 + eps * eps)


@register
@dataclass(frozen=True)
class Grip(Term):
    """Lateral grip capacity [g], maximised, weighted by the lap's demand.

    At every sample, each tyre's peak lateral force at its instantaneous vertical load
    (Pacejka '94 with the thesis's Appendix A coefficients, or a ``.tir`` file) is summed
    per axle; an axle's limit is that sum over its share of the car's weight (its static
    axle load over the total), in g; the car's capacity is the smooth minimum of the
    front and rear limits (within ``smoothing_g`` of the hard minimum).

    The samples are weighted by the demand ``w_i = (a_y,i / max|a_y|)^2``: the value is
    ``sum w_i cap_i / sum w_i``. Why: capacity matters where the lap asks for grip -- in
    the corners, in proportion to how hard -- and not on the straights, where the load
    transfer that lowers it is small anyway; the square makes the heaviest corners count
    most, is smooth, scale-free, and needs no threshold. A shortfall weighting
    (``max(0, demand - capacity)``) was rejected: with the lap's own grip limit near the
    car's, it is zero almost everywhere and its gradient is too.

    Parameters
    ----------
    front_tyre, rear_tyre : str
        A bundled tyre (``goodyear_20x6.5-13``, ``goodyear_20x8.0-13``) or a ``.tir`` path.
    front, rear : tuple of str, optional
        The Tyre elements of each axle (default: read from the wheel coordinates' ``axle``).
    smoothing_g : float
        Width of the smooth minimum [g].
    """

    kind: ClassVar[str] = "grip"
    unit: ClassVar[str] = "g"
    sense: ClassVar[str] = "max"
    front_tyre: str = "goodyear_20x6.5-13"
    rear_tyre: str = "goodyear_20x8.0-13"
    front: tuple | None = None
    rear: tuple | None = None
    smoothing_g: float = 0.01
    relative_to: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.smoothing_g, (int, float)) and self.smoothing_g > 0):
            raise ObjectiveError(f"objective term 'grip': smoothing_g = {self.smoothing_g!r} must be positive")
        for ref in (self.front_tyre, self.rear_tyre):
            tyre_model(ref, Path(self.relative_to) if self.relative_to else None)  # check early

    def axles(self, model) -> tuple[list[str], list[str]]:
        """Tyre element names of the front and rear axle."""
        from damper_casadi.symbolic import Tyre

        tyres = [e for e in model.topology.elements if isinstance(e, Tyre)]
        if self.front is not None and self.rear is not None:
            names = {t.name for t in tyres}
            bad = [n for n in (*self.front, *self.rear) if n not in names]
            if bad:
                raise ObjectiveError(f"objective term 'grip': no tyre(s) {', '.join(bad)} in model "
                                     f"'{model.name}'; tyres: {', '.join(sorted(names))}")
            return list(self.front), list(self.rear)
        coords = {c.symbol: c for c in model.topology.coordinates}
        out = {"front": [], "rear": []}
        for t in tyres:
            axles = {coords[s].axle for s in t.point.free_symbols if s in coords and coords[s].axle}
            if len(axles) == 1:
                out[axles.pop()].append(t.name)
        if not out["front"] or not out["rear"]:
            raise ObjectiveError(
                f"objective term 'grip' needs front and rear tyres; model '{model.name}' has tyres "
                f"{', '.join(t.name for t in tyres) or 'none'} whose wheel coordinates name no front/rear axle: "
                f"give front = [...] and rear = [...]"
            )
        return out["front"], out["rear"]

    def capacity(self, loads_front, loads_rear, share_front, weight_n, m=np, hard: bool = False):
        """Capacity [g] from the tyre loads [N] (lists), the front axle's weight share and
        the total static load [N]."""
        rel = Path(self.relative_to) if self.relative_to else None
        ft, rt = tyre_model(self.front_tyre, rel), tyre_model(self.rear_tyre, rel)
        af = sum(ft.peak(f, m) for f in loads_front) / (share_front * weight_n)
        ar = sum(rt.peak(f, m) for f in loads_rear) / ((1 - share_front) * weight_n)
        if hard:
            return m.fmin(af, ar) if m is ca else np.minimum(af, ar)
        return smooth_min(af, ar, self.smoothing_g, m)

    def bind(self, problem) -> BoundTerm:
        front, rear = self.axles(problem.model)
        loads = [f"{t}.load" for t in front + rear]
        _need_outputs(problem, loads, self.kind)
        _rate_only(problem, self.kind, "the axles' weight shares")
        _, y0 = _static(problem)
        dyn = problem.model.dynamics
        static = {t: y0[dyn.output_index(f"{t}.load")] for t in front + rear}
        weight = sum(static.values())
        share = sum(static[t] for t in front) / weight
        lap, _ = problem.fit_inputs()
        ay = np.asarray(lap.ay, dtype=float)
        amax = float(np.max(np.abs(ay)))
        if not amax > 0:
            raise ObjectiveError("objective term 'grip': the lap has no lateral acceleration to weight the samples by")
        w = (ay / amax) ** 2 * problem.objective_mask()
        wsum = float(np.sum(w))

        def contributions(ctx):
            lf = [ctx.output(f"{t}.load") for t in front]
            lr = [ctx.output(f"{t}.load") for t in rear]
            cap = self.capacity(lf, lr, share, weight, m=ca)
            return ctx.d[0] * cap, cap

        return BoundTerm(self, "grip", "g", -1, False, w[None, :], contributions, lambda S, n, m: S[0] / wsum,
                         "capacity", "g")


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
    unit: ClassVar[str] = "N"
    tyres: tuple | None = None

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

        return BoundTerm(self, "road holding", "N", +1, True, qs, contributions, lambda S, n, m: m.sqrt(S[0] / n),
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
        return BoundTerm(self, "comfort", "m/s^2", +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0] / n), f"body acceleration ({where})", "m/s^2")


@register
@dataclass(frozen=True)
class Travel(Term):
    """Suspension travel from static [m] of every spring (or ``springs``): RMS (least
    squares) or a smooth peak, the 16-norm ``(mean (s/1 m)^16)^(1/16)``, which lies within
    a few percent of the true peak on a lap's worth of samples and is differentiable."""

    kind: ClassVar[str] = "travel"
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


@dataclass(frozen=True)
class CallableTerm(Term):
    """Your own term: ``fn(outputs)`` gives a per-sample scalar from a dict of the named
    model outputs (CasADi expressions: use arithmetic and ``casadi`` functions such as
    ``ca.sqrt``, ``ca.tanh``); ``aggregate = "rms"`` takes the RMS over the samples (least
    squares), ``"mean"`` the mean. ``sense = "max"`` maximises it.

    Example: the RMS difference of the front tyres' loads::

        CallableTerm(lambda y: y["tyre_lf.load"] - y["tyre_rf.load"],
                     outputs=("tyre_lf.load", "tyre_rf.load"), name="front_split", unit="N")
    """

    kind: ClassVar[str] = "callable"
    fn: Callable | None = None
    outputs: tuple = ()
    name: str = "user"
    unit_: str = ""
    aggregate: str = "rms"
    sense_: str = "min"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not callable(self.fn):
            raise ObjectiveError("CallableTerm: fn must be a function of a dict of outputs")
        if self.aggregate not in ("rms", "mean"):
            raise ObjectiveError(f"CallableTerm: aggregate = {self.aggregate!r}; allowed: rms, mean")
        if self.sense_ not in ("min", "max"):
            raise ObjectiveError(f"CallableTerm: sense = {self.sense_!r}; allowed: min, max")

    @property
    def label(self) -> str:
        return self.name

    def bind(self, problem) -> BoundTerm:
        _need_outputs(problem, list(self.outputs), self.name)
        rms = self.aggregate == "rms"

        def contributions(ctx):
            r = self.fn({n: ctx.output(n) for n in self.outputs})
            return (r * r if rms else r), r

        value = (lambda S, n, m: m.sqrt(S[0] / n)) if rms else (lambda S, n, m: S[0] / n)
        return BoundTerm(self, self.name, self.unit_, +1 if self.sense_ == "min" else -1, rms,
                         np.zeros((0, problem.n_samples)), contributions, value, self.name, self.unit_)


# --- the objective --------------------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """The terms a fit minimises (see the module docstring for how they combine)."""

    terms: tuple = (LoadTransfer(),)

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        if not terms:
            raise ObjectiveError("an objective needs at least one term")
        for t in terms:
            if not isinstance(t, Term):
                raise ObjectiveError(f"objective term {t!r} is not a Term")
        object.__setattr__(self, "terms", terms)

    @classmethod
    def of(cls, what) -> "Objective":
        """An Objective from an Objective, a Term, a list of Terms or an output name."""
        if isinstance(what, Objective):
            return what
        if what is None:
            return cls()
        if isinstance(what, Term):
            return cls((what,))
        if isinstance(what, str):
            return cls((LoadTransfer(),)) if what == "dW" else cls((SumOfSquares(output=what),))
        return cls(tuple(what))

    @property
    def single(self) -> bool:
        return len(self.terms) == 1

    def is_thesis(self) -> bool:
        return self.single and isinstance(self.terms[0], SumOfSquares) and self.terms[0].output == "dW"


def parse_objective(table, where: str, relative_to: Path | None = None) -> Objective:
    """A problem file's ``[objective]`` table: ``output = NAME``, ``kind = KIND`` (with that
    kind's options), or ``terms = [{ kind = ..., weight = ..., ... }, ...]``."""
    if not isinstance(table, dict):
        raise ObjectiveError(f"{where}: 'objective' must be a table ([objective])")
    keys = set(table)
    if not keys:
        return Objective()
    if keys == {"output"}:
        out = table["output"]
        if not isinstance(out, str) or not out:
            raise ObjectiveError(f"{where}: [objective] output = {out!r} must name a model output")
        return Objective.of(out)
    if "terms" in table:
        if keys != {"terms"}:
            raise ObjectiveError(f"{where}: [objective] terms = [...] stands alone; also found "
                                 f"{', '.join(sorted(keys - {'terms'}))}")
        terms = table["terms"]
        if not isinstance(terms, list) or not terms or not all(isinstance(t, dict) for t in terms):
            raise ObjectiveError(f"{where}: [objective] terms must be a non-empty list of tables "
                                 f"{{ kind = ..., weight = ... }}")
        return Objective(tuple(_term(t, f"{where}: [objective] terms[{i}]", relative_to) for i, t in enumerate(terms)))
    if "kind" in table:
        return Objective((_term(table, f"{where}: [objective]", relative_to),))
    raise ObjectiveError(f"{where}: [objective] needs output = NAME, kind = KIND or terms = [...]; got "
                         f"{', '.join(sorted(keys))}")


def term_from_dict(d: dict, where: str = "objective term", relative_to: Path | None = None) -> Term:
    return _term(d, where, relative_to)


def _term(d: dict, where: str, relative_to: Path | None) -> Term:
    import dataclasses

    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in TERM_KINDS:
        raise ObjectiveError(f"{where}: kind = {kind!r}; allowed: {', '.join(sorted(TERM_KINDS))}")
    cls = TERM_KINDS[kind]
    allowed = {f.name for f in dataclasses.fields(cls) if f.init and f.name != "relative_to"}
    bad = sorted(set(d) - allowed)
    if bad:
        raise ObjectiveError(f"{where}: {kind} has no option(s) {', '.join(bad)}; options: "
                             f"{', '.join(sorted(allowed))}")
    if "weight" in d:
        w = d["weight"]
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(float(w)) or w <= 0:
            raise ObjectiveError(f"{where}: weight = {w!r} must be a positive finite number")
        d["weight"] = float(w)
    for k in ("x", "y"):
        if k in d and isinstance(d[k], str):
            from damper_casadi.params import ParamSpec, parse_value

            d[k] = parse_value(Path(where), "objective", k, d[k], ParamSpec(k, "length", f"offset {k}", "any"),
                               "si")[0]
    for k in ("front", "rear", "tyres", "springs"):
        if k in d:
            if not isinstance(d[k], list) or not all(isinstance(x, str) for x in d[k]):
                raise ObjectiveError(f"{where}: {k} must be a list of element names")
            d[k] = tuple(d[k])
    for k, v in d.items():
        f = next(f for f in dataclasses.fields(cls) if f.name == k)
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if t == "float" and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ObjectiveError(f"{where}: {k} = {v!r} must be a number")
        if t in ("str", "str | None") and not isinstance(v, str):
            raise ObjectiveError(f"{where}: {k} = {v!r} must be a string")
    if cls is Grip and relative_to is not None:
        d["relative_to"] = str(relative_to)
    try:
        return cls(**d)
    except ObjectiveError as e:
        raise ObjectiveError(f"{where}: {e}") from None
    except DamperCasadiError as e:
        raise ObjectiveError(f"{where}: {e}") from None


# --- an objective bound to a problem ---------------------------------------------------------


class BoundObjective:
    """A problem's objective terms (and the terms its constraints bound), bound: the
    per-sample function of all of them, their data, and how the sums become values and the
    quantity the NLP minimises.

    Parameters
    ----------
    problem : FitProblem
    extra : sequence of Term
        Terms evaluated too but not in the objective (epsilon constraints).
    """

    def __init__(self, problem, extra=()):
        from damper_casadi.emit.dynamics import SX_OPTIONS

        self.problem = problem
        self.objective = problem.objective_terms
        self.n_samples = problem.n_samples
        self.terms = [t.bind(problem) for t in self.objective.terms]
        self.extra = [t.bind(problem) for t in extra]
        self.all = self.terms + self.extra
        mask = problem.objective_mask()
        self.masked = bool(np.any(mask == 0))  # a settling window: contributions there count zero
        self.n_counted = int(mask.sum())
        rows = [b.data for b in self.all] + ([mask[None, :]] if self.masked else [])
        self.data = np.vstack(rows) if any(r.shape[0] for r in rows) else np.zeros((0, self.n_samples))
        for b in self.all:
            if b.data.shape[1] != self.n_samples:
                raise ObjectiveError(f"objective term '{b.label}': data for {b.data.shape[1]} samples, the lap "
                                     f"has {self.n_samples}")
        dyn = problem.model.dynamics
        self.nd = self.data.shape[0]
        x = ca.SX.sym("x", dyn.nx)
        u = ca.SX.sym("u", len(dyn.input_names))
        d = ca.SX.sym("d", self.nd)
        p = ca.SX.sym("p", len(dyn.param_names))
        cs, sig = [], []
        k = 0
        for b in self.all:
            ctx = SampleContext(x, u, p, d[k:k + b.data.shape[0]], problem.model)
            c, s = b.contributions(ctx)
            cs.append(c * d[self.nd - 1] if self.masked else c)
            sig.append(s)
            k += b.data.shape[0]
        self.sample = ca.Function("objective_sample", [x, u, d, p], [ca.vertcat(*cs), ca.vertcat(*sig)],
                                  ["x", "u", "d", "p"], ["c", "signal"], SX_OPTIONS)
        self.nc = len(self.all)

    # --- values -----------------------------------------------------------------------------

    def values(self, S, m=np) -> list:
        """Every bound term's value from the sums ``S`` of the contributions over the samples."""
        return [b.value([S[i]], self.n_counted, m) for i, b in enumerate(self.all)]

    def nlp_objective(self, values, scales, m=np):
        """The quantity minimised (before normalisation): one term in its own form, several
        as ``sum w s v / |v(start)|`` over the sum of the weights."""
        if len(self.terms) == 1:
            return self.terms[0].nlp_form(values[0])
        wsum = sum(b.term.weight for b in self.terms)
        return sum(b.term.weight * b.sense * values[i] / scales[i] for i, b in enumerate(self.terms)) / wsum

    def reported(self, values, scales) -> float:
        """The objective as reported: one term's value (``||dW||`` [N] for the thesis's), or
        the weighted sum of the terms relative to their start values (dimensionless, lower
        is better)."""
        if len(self.terms) == 1:
            return float(values[0])
        return float(self.nlp_objective(values, scales, np))

    @property
    def label(self) -> str:
        if len(self.terms) == 1:
            return self.terms[0].label
        return "weighted objective"

    @property
    def unit(self) -> str:
        return self.terms[0].unit if len(self.terms) == 1 else ""

    @property
    def sense(self) -> int:
        """+1 when a lower reported value is better, -1 when higher is (one term to maximise)."""
        return self.terms[0].sense if len(self.terms) == 1 else +1

    # --- numeric evaluation ---------------------------------------------------------------------

    def _samples(self, X: np.ndarray, U: np.ndarray, p: np.ndarray):
        """(contributions, signals) at every sample of a trajectory; the mapped function is
        built once per length and the last trajectory's values are kept (a solve asks for
        both of the start's and of the optimum's)."""
        key = (id(X), id(U), X.shape, np.asarray(p, dtype=float).tobytes())
        last = self.__dict__.get("_last_samples")
        if last is not None and last[0] == key and last[1] is X and last[2] is U:
            return last[3]
        maps = self.__dict__.setdefault("_maps", {})
        n = X.shape[0]
        if n not in maps:
            maps[n] = self.sample.map(n)
        C, Sg = maps[n](X.T, U.T, self.data, p)
        out = (np.asarray(C), np.asarray(Sg))
        self.__dict__["_last_samples"] = (key, X, U, out)
        return out

    def sums(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The sums of the contributions over a trajectory (``X``: samples x nx, ``U``:
        samples x nu)."""
        return self._samples(X, U, p)[0].sum(axis=1)

    def signals(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(terms, samples): each bound term's per-sample signal (what its plot shows)."""
        return self._samples(X, U, p)[1]

    def evaluate(self, trajectory, values: dict) -> list[float]:
        """Every bound term's value on a simulated trajectory at parameter ``values``."""
        dyn = self.problem.model.dynamics
        p = dyn.parameter_vector(values)
        return [float(v) for v in self.values(self.sums(trajectory.x, trajectory.u, p))]
