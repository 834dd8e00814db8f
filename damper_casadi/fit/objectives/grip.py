"""The grip term: the lap's lateral grip capacity [g], from each tyre's peak force at its load
(Pacejka ``.tir`` files or the bundled Goodyear tyres), maximised."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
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

# --- grip ----------------------------------------------------------------------------------


#: the directions a tyre's peak lateral force is taken in (see :meth:`TyrePeak.peak`)
PEAK_DIRECTIONS = ("mean", "positive", "negative")


@dataclass(frozen=True)
class TyrePeak:
    """The peak lateral force of a tyre [N] as a smooth function of its vertical load [N]."""

    name: str
    kind: str  # "pacejka94" or "mf52"
    coefficients: tuple
    source: str = ""

    def peak(self, fz, m=np, direction: str = "mean"):
        """Peak lateral force [N] at load ``fz`` [N].

        The curve's vertical shift (``Sv``: conicity and ply steer, 107 N of the bundled front
        tyre's 1019 N at 689 N) makes the peak differ with the direction of slip (1127 N one way,
        912 N the other). ``direction``: ``"mean"`` (the default: the mean of the two, the
        shift dropped; a lap turns both ways, an axle's two tyres are mounted mirrored, and the
        objectives are left-right symmetric), ``"positive"`` or ``"negative"`` (the peak in that
        direction of slip, as a magnitude)."""
        if direction not in PEAK_DIRECTIONS:
            raise ObjectiveError(f"peak direction {direction!r}; allowed: {', '.join(PEAK_DIRECTIONS)}")
        sign = {"mean": 0.0, "positive": 1.0, "negative": -1.0}[direction]
        if self.kind == "pacejka94":
            a = self.coefficients
            Z = -fz / 1000.0  # the thesis's code: load in kN, taken negative
            D = (a[1] * Z + a[2]) * Z  # zero camber
            Sv = a[11] * Z + a[12]
            return -(D + sign * Sv)
        c = dict(self.coefficients)
        fz0 = c["FNOMIN"] * c.get("LFZO", 1.0)
        dfz = (fz - fz0) / fz0
        muy = (c["PDY1"] + c.get("PDY2", 0.0) * dfz) * c.get("LMUY", 1.0)
        svy = fz * (c.get("PVY1", 0.0) + c.get("PVY2", 0.0) * dfz) * c.get("LVY", 1.0) * c.get("LMUY", 1.0)
        return muy * fz + sign * svy


def bundled_tyres() -> dict[str, TyrePeak]:
    from damper_casadi.fit.tire import GOODYEAR_20x6_5_13, GOODYEAR_20x8_0_13

    return {
        "goodyear_20x6.5-13": TyrePeak("goodyear_20x6.5-13", "pacejka94", GOODYEAR_20x6_5_13,
                                       "thesis Appendix A, front"),
        "goodyear_20x8.0-13": TyrePeak("goodyear_20x8.0-13", "pacejka94", GOODYEAR_20x8_0_13,
                                       "thesis Appendix A, rear"),
    }


def tyre_path(ref: str, relative_to: Path | str | None = None) -> Path:
    """A tyre reference as a path, a relative one taken from ``relative_to`` (the file that
    names it): where a ``.tir`` reference is read from."""
    p = Path(ref)
    return Path(relative_to) / p if not p.is_absolute() and relative_to is not None else p


def tyre_model(ref: str, relative_to: Path | None = None) -> TyrePeak:
    """A bundled tyre by name, or a Magic Formula 5.2 ``.tir`` file by path."""
    tyres = bundled_tyres()
    if ref in tyres:
        return tyres[ref]
    p = tyre_path(ref, relative_to)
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
    peak_direction : {"mean", "positive", "negative"}
        Which peak of each tyre (see :meth:`TyrePeak.peak`): the mean of the two directions of
        slip (default; the curve's vertical shift, worth 0.156 g of an axle's capacity between
        the two directions with the bundled tyres, dropped), or one direction's.
    """

    kind: ClassVar[str] = "grip"
    static_reference: ClassVar[bool] = True
    unit: ClassVar[str] = "g"
    sense: ClassVar[str] = "max"
    front_tyre: str = "goodyear_20x6.5-13"
    rear_tyre: str = "goodyear_20x8.0-13"
    front: tuple | None = None
    rear: tuple | None = None
    smoothing_g: float = 0.01
    peak_direction: str = "mean"
    relative_to: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.smoothing_g, (int, float)) and self.smoothing_g > 0):
            raise ObjectiveError(f"objective term 'grip': smoothing_g = {self.smoothing_g!r} must be positive")
        if self.peak_direction not in PEAK_DIRECTIONS:
            raise ObjectiveError(f"objective term 'grip': peak_direction = {self.peak_direction!r}; allowed: "
                                 f"{', '.join(PEAK_DIRECTIONS)}")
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
        d = self.peak_direction
        af = sum(ft.peak(f, m, d) for f in loads_front) / (share_front * weight_n)
        ar = sum(rt.peak(f, m, d) for f in loads_rear) / ((1 - share_front) * weight_n)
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

        return BoundTerm(self, self.label, "g", -1, False, w[None, :], contributions, lambda S, n, m: S[0] / wsum,
                         "capacity", "g")
