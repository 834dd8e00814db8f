"""Frozen element descriptions of a suspension topology (SymPy only).

Positions are *vertical* positions (up positive) measured from the position where every
spring and tyre is unstretched, so static deflections come out of the static equilibrium
and gravity is an ordinary potential. Angles are in radians.

Sign conventions used by every element that joins two points ``a`` and ``b``:

* ``extension = pos(a) - pos(b)``; put the upper point (body corner) first and the lower
  point (wheel) second so that extension is the suspension's length change
  (positive in rebound, negative in bump);
* a spring stores ``k/2 * (extension - free_extension)**2``;
* a damper pushes ``a`` and ``b`` apart with ``-law(d extension/dt)``: it resists the motion;
* an inerter adds ``b/2 * (d extension/dt)**2`` to the kinetic energy, which is how an
  inertance enters the mass matrix.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Protocol, Union, runtime_checkable

import numpy as np
import sympy as sp

from damper_casadi.errors import ParameterError

Expr = sp.Expr
ExprLike = Union["Coordinate", "Point", sp.Expr, int, float]

#: roles a coordinate can play; used to label mode shapes.
COORDINATE_ROLES = ("heave", "roll", "pitch", "wheel", "other")
SIDES = ("left", "right", None)
AXLES = ("front", "rear", None)


def symbol(name: str) -> sp.Symbol:
    """The real SymPy symbol used for ``name`` everywhere in damper_casadi."""
    return sp.Symbol(name, real=True)


def symbols(names: str) -> tuple[sp.Symbol, ...]:
    """Real SymPy symbols from a space- or comma-separated string of names."""
    parts = [p for p in names.replace(",", " ").split() if p]
    return tuple(symbol(p) for p in parts)


@dataclass(frozen=True)
class Coordinate:
    """A generalised coordinate.

    Parameters
    ----------
    name : str
        Symbol name, also the name of the state (``name`` and ``name_dot``).
    kind : {"translation", "rotation"}
        A vertical position [m] or an angle [rad].
    role : {"heave", "roll", "pitch", "wheel", "other"}
        What the coordinate describes; used to label mode shapes.
    side, axle : str or None
        For wheel coordinates: ``"left"``/``"right"`` and ``"front"``/``"rear"``.
    description : str
        Free text for tables and reports.
    held : bool
        False for a coordinate no spring holds (a strut node between a damper and an
        inerter): only its velocity enters the equations, its static position is left at 0
        and the linear analyses drop it.
    """

    name: str
    kind: str = "translation"
    role: str = "other"
    side: str | None = None
    axle: str | None = None
    description: str = ""
    held: bool = True

    @property
    def symbol(self) -> sp.Symbol:
        return symbol(self.name)

    @property
    def unit(self) -> str:
        return "rad" if self.kind == "rotation" else "m"

    def _sympy_(self) -> sp.Symbol:  # lets sympify() and arithmetic accept a Coordinate
        return self.symbol

    # arithmetic with numbers, expressions and other coordinates gives SymPy expressions in
    # the coordinates' symbols (``roll - (zlf - zrf) / tf``)
    def __add__(self, other):
        return self.symbol + as_expr(other)

    def __radd__(self, other):
        return as_expr(other) + self.symbol

    def __sub__(self, other):
        return self.symbol - as_expr(other)

    def __rsub__(self, other):
        return as_expr(other) - self.symbol

    def __mul__(self, other):
        return self.symbol * as_expr(other)

    def __rmul__(self, other):
        return as_expr(other) * self.symbol

    def __truediv__(self, other):
        return self.symbol / as_expr(other)

    def __rtruediv__(self, other):
        return as_expr(other) / self.symbol

    def __pow__(self, other):
        return self.symbol ** as_expr(other)

    def __neg__(self):
        return -self.symbol

    def __pos__(self):
        return self.symbol

    def __repr__(self) -> str:
        extra = "".join(
            f", {k}={getattr(self, k)!r}"
            for k in ("role", "side", "axle")
            if getattr(self, k) not in (None, "other")
        )
        return f"Coordinate({self.name!r}, kind={self.kind!r}{extra})"


@dataclass(frozen=True)
class Point:
    """A named point whose vertical position is an expression of coordinates and inputs.

    Use :func:`body_point` for a point fixed on a rigid body.
    """

    name: str
    z: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "z", sp.sympify(self.z))

    def _sympy_(self) -> Expr:
        return self.z


def as_expr(x: ExprLike) -> Expr:
    """The vertical-position (or value) expression of a coordinate, point or expression."""
    if isinstance(x, Coordinate):
        return x.symbol
    if isinstance(x, Point):
        return x.z
    return sp.sympify(x)


def body_point(
    name: str,
    heave: ExprLike,
    roll: ExprLike | None = None,
    pitch: ExprLike | None = None,
    x: ExprLike = 0,
    y: ExprLike = 0,
    exact: bool = False,
) -> Point:
    """A point of a rigid body at ``x`` forward and ``y`` left of its centre of gravity.

    Small angles (default): ``z = heave + y*roll - x*pitch``, so positive roll lifts
    the left side and positive pitch lowers the nose, as in the thesis's 7DOF code
    (the front corners move with ``-Lf*theta``). With ``exact=True`` the angles enter
    through ``sin``.
    """
    z = as_expr(heave)
    f = sp.sin if exact else (lambda a: a)
    if roll is not None:
        z = z + as_expr(y) * f(as_expr(roll))
    if pitch is not None:
        z = z - as_expr(x) * f(as_expr(pitch))
    return Point(name, z)


@dataclass(frozen=True)
class Body:
    """A rigid body: a mass moving vertically and inertias about its rotation coordinates.

    Parameters
    ----------
    name : str
    mass : expression
        Mass [kg].
    z : coordinate or expression
        Vertical position of the centre of gravity [m].
    rotations : tuple of (coordinate or expression, inertia) pairs
        Each rotation angle [rad] with its moment of inertia [kg*m^2].
    weight : bool
        Whether gravity acts on it (False for a strut node no spring holds: its weight would
        make it creep through its damper, with no static state to start from).
    """

    name: str
    mass: Expr
    z: Expr
    rotations: tuple = ()
    weight: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", sp.sympify(self.mass))
        object.__setattr__(self, "z", as_expr(self.z))
        object.__setattr__(
            self,
            "rotations",
            tuple((as_expr(a), sp.sympify(i)) for a, i in self.rotations),
        )


# --- damper laws -------------------------------------------------------------------


@dataclass(frozen=True)
class LinearDamperLaw:
    """``F = c * v`` with ``c`` [N*s/m]."""

    c: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "c", sp.sympify(self.c))

    def force(self, v: Expr) -> Expr:
        return self.c * v

    @property
    def parameters(self) -> tuple[Expr, ...]:
        return (self.c,)

    #: the quantity kind of each entry of :attr:`parameters` (see ``damper_casadi.params.KINDS``)
    parameter_kinds = ("damping",)

    @property
    def ordered_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """Pairs ``(lo, hi)`` of parameters a physical damper keeps ``lo <= hi`` (none here)."""
        return ()

    #: ``(rest slope, high-speed slope)`` pairs: setting each first to its second gives the
    #: law's slope at high piston speed about rest (the modal damping at high speed); one slope
    high_speed_pairs = ()


@dataclass(frozen=True)
class KneeDamperLaw:
    """Smooth bilinear knee: ``F = c2*v + (c1 - c2)*vt*tanh(v/vt)``.

    Slope ``c1`` [N*s/m] at low speed, ``c2`` [N*s/m] at high speed, knee at
    ``vt`` [m/s]. The tanh blend stands in for the thesis's sharp knee so that the
    optimiser sees true derivatives; its linearisation about ``v = 0`` is ``c1``.
    """

    c1: Expr
    c2: Expr
    vt: Expr

    def __post_init__(self) -> None:
        for k in ("c1", "c2", "vt"):
            object.__setattr__(self, k, sp.sympify(getattr(self, k)))

    def force(self, v: Expr) -> Expr:
        return self.c2 * v + (self.c1 - self.c2) * self.vt * sp.tanh(v / self.vt)

    @property
    def parameters(self) -> tuple[Expr, ...]:
        return (self.c1, self.c2, self.vt)

    parameter_kinds = ("damping", "damping", "velocity")

    @property
    def ordered_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """``(c2, c1)``: a digressive knee keeps its high-speed slope below its low-speed one
        (the problem files' ``c2_le_c1`` constraint)."""
        return ((self.c2, self.c1),)

    @property
    def high_speed_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """``(c1, c2)``: above the knee the slope is ``c2``."""
        return ((self.c1, self.c2),)


def law_record(law) -> dict | None:
    """A damper law as data: its class's name and each field as a parameter name (a string),
    a number, a flag, a parameter times a number (``{"parameter": "c", "times": 2.0}``: the
    half car's merged corners) or a list of those, so that a result file can rebuild the law by
    :func:`law_from_record` without evaluating any text. None when a field is an expression
    of several symbols (a user's law written in terms of ``c + d``): such a law cannot be
    rebuilt from data alone."""
    import dataclasses

    def enc(x):
        if isinstance(x, (tuple, list)):
            items = [enc(i) for i in x]
            return None if any(i is None for i in items) else items
        if isinstance(x, bool):
            return x
        if isinstance(x, (int, float)):
            return float(x)
        x = sp.sympify(x)
        if isinstance(x, sp.Symbol):
            return x.name
        if x.is_number:
            return float(x)
        coeff, rest = x.as_coeff_Mul()
        if isinstance(rest, sp.Symbol) and coeff.is_number:  # a merged pair of corners: 2*c
            return {"parameter": rest.name, "times": float(coeff)}
        return None

    if type(law).__name__ not in DAMPER_LAWS or not dataclasses.is_dataclass(law):
        return None
    fields = {f.name: enc(getattr(law, f.name)) for f in dataclasses.fields(law)}
    if any(v is None for v in fields.values()):
        return None
    return {"law": type(law).__name__, "fields": fields}


def law_from_record(record: dict, where: str = "law record"):
    """The damper law a :func:`law_record` describes, its parameters as plain SymPy symbols.
    Only the bundled laws (:data:`DAMPER_LAWS`) are built, each field only from a parameter
    name (an identifier), a number, a flag or a list of those: nothing in the record runs as
    code. Raises ParameterError naming ``where`` and what is wrong."""
    import dataclasses
    import math

    if not isinstance(record, dict) or not isinstance(record.get("fields"), dict):
        raise ParameterError(f"{where}: no law fields (a table of the law's fields)")
    name = record.get("law")
    cls = DAMPER_LAWS.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ParameterError(f"{where}: law {name!r} is not a bundled damper law; allowed: "
                            f"{', '.join(DAMPER_LAWS)}")
    allowed = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(record["fields"]) - allowed)
    if bad:
        raise ParameterError(f"{where}: {name} has no field(s) {', '.join(map(str, bad))}; allowed: "
                            f"{', '.join(sorted(allowed))}")

    def dec(x, key):
        if isinstance(x, list):
            return tuple(dec(i, key) for i in x)
        if isinstance(x, bool):
            return x
        if isinstance(x, (int, float)) and math.isfinite(x):
            return float(x)
        if isinstance(x, str) and x.isidentifier() and x.isascii():
            return sp.Symbol(x)
        if isinstance(x, dict) and set(x) == {"parameter", "times"} and isinstance(x["parameter"], str) and \
                x["parameter"].isidentifier() and x["parameter"].isascii() and \
                isinstance(x["times"], (int, float)) and not isinstance(x["times"], bool) and math.isfinite(x["times"]):
            return sp.Float(x["times"]) * sp.Symbol(x["parameter"])
        raise ParameterError(f"{where}: {name} field {key!r} = {x!r}: allowed are a parameter name, a finite "
                            f"number, a parameter times a number ({{parameter, times}}), true/false or a list of "
                            f"those")

    try:
        return cls(**{k: dec(v, k) for k, v in record["fields"].items()})
    except ParameterError:
        raise
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{where}: {name} cannot be built from its fields: {e}") from None


def _knee(c1, c2, vt, v):
    """The smooth bilinear knee: slope ``c1`` below ``vt``, ``c2`` above."""
    return c2 * v + (c1 - c2) * vt * sp.tanh(v / vt)


def _blend(bump, rebound, v, width):
    """``bump`` for v < 0 and ``rebound`` for v > 0, joined smoothly across zero over
    ``width`` [m/s]: ``bump + s(v) (rebound - bump)`` with ``s = (1 + tanh(v/width))/2``. Both
    sides vanish at zero, so the force does; its slope there is the mean of the two."""
    return bump + (1 + sp.tanh(v / width)) / 2 * (rebound - bump)


#: the width [m/s] of the blend across zero velocity of the asymmetric laws: a fifth of a
#: typical knee velocity (0.05 m/s), so each side keeps its own low-speed slope beyond about
#: twice it, and wide enough that a large bump/rebound difference does not make a kink the
#: integrator and the optimiser must resolve
BLEND_WIDTH = 0.01


@dataclass(frozen=True)
class AsymmetricKneeLaw:
    """A four-way damper: separate low-speed slope, high-speed slope and knee velocity in
    bump (compression, extension velocity ``v < 0``) and in rebound (``v > 0``),

    ``F = Fb(v) + s(v) (Fr(v) - Fb(v))``, ``Fx = c2x v + (c1x - c2x) vtx tanh(v/vtx)``,
    ``s = (1 + tanh(v/w))/2`` with the blend width ``w`` [m/s] (:data:`BLEND_WIDTH`).

    Smooth everywhere (so Ipopt sees true derivatives), zero at zero velocity, and
    dissipative (``F v >= 0``) for non-negative slopes: both sides have the sign of ``v`` and
    the blend is a convex combination of them.
    """

    c1_bump: Expr
    c2_bump: Expr
    vt_bump: Expr
    c1_rebound: Expr
    c2_rebound: Expr
    vt_rebound: Expr
    blend: float = BLEND_WIDTH

    def __post_init__(self) -> None:
        for k in ("c1_bump", "c2_bump", "vt_bump", "c1_rebound", "c2_rebound", "vt_rebound"):
            object.__setattr__(self, k, sp.sympify(getattr(self, k)))

    def force(self, v: Expr) -> Expr:
        fb = _knee(self.c1_bump, self.c2_bump, self.vt_bump, v)
        fr = _knee(self.c1_rebound, self.c2_rebound, self.vt_rebound, v)
        return _blend(fb, fr, v, self.blend)

    @property
    def parameters(self) -> tuple[Expr, ...]:
        return (self.c1_bump, self.c2_bump, self.vt_bump, self.c1_rebound, self.c2_rebound, self.vt_rebound)

    parameter_kinds = ("damping", "damping", "velocity", "damping", "damping", "velocity")

    @property
    def ordered_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """Digressive on both sides: ``c2 <= c1`` in bump and in rebound."""
        return ((self.c2_bump, self.c1_bump), (self.c2_rebound, self.c1_rebound))

    @property
    def high_speed_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """Each side's ``c1`` to its ``c2``."""
        return ((self.c1_bump, self.c2_bump), (self.c1_rebound, self.c2_rebound))


@dataclass(frozen=True)
class MultiKneeLaw:
    """A symmetric damper with ``N`` knees: ``F = cN v + sum_k (c(k-1) - ck) vk tanh(v/vk)``.

    The slope is ``c0`` at zero velocity and ``cN`` at high speed; with knees a few times
    apart it is close to ``ck`` between ``vk`` and ``v(k+1)`` -- digressive when the slopes
    fall, progressive when they rise.

    Parameters
    ----------
    slopes : tuple
        ``c0 .. cN`` [N*s/m].
    knees : tuple
        ``v1 < .. < vN`` [m/s].
    """

    slopes: tuple
    knees: tuple

    def __post_init__(self) -> None:
        object.__setattr__(self, "slopes", tuple(sp.sympify(c) for c in self.slopes))
        object.__setattr__(self, "knees", tuple(sp.sympify(v) for v in self.knees))
        if len(self.knees) < 1 or len(self.slopes) != len(self.knees) + 1:
            raise ValueError(f"MultiKneeLaw: {len(self.knees)} knee(s) need {len(self.knees) + 1} slopes, "
                             f"got {len(self.slopes)}")

    def force(self, v: Expr) -> Expr:
        c, k = self.slopes, self.knees
        return c[-1] * v + sp.Add(*[(c[i] - c[i + 1]) * k[i] * sp.tanh(v / k[i]) for i in range(len(k))])

    @property
    def parameters(self) -> tuple[Expr, ...]:
        return (*self.slopes, *self.knees)

    @property
    def parameter_kinds(self) -> tuple[str, ...]:
        return ("damping",) * len(self.slopes) + ("velocity",) * len(self.knees)

    @property
    def ordered_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """Digressive: each slope at most the one before it; the knees in order."""
        c, k = self.slopes, self.knees
        return tuple((c[i + 1], c[i]) for i in range(len(c) - 1)) + tuple((k[i], k[i + 1]) for i in range(len(k) - 1))

    @property
    def high_speed_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        """Every slope to the last one (above the last knee the slope is ``cN``)."""
        c = self.slopes
        return tuple((c[i], c[-1]) for i in range(len(c) - 1))


def _smooth_ramp(x, eps):
    """``max(0, x)`` smoothed over ``eps``: ``(x + sqrt(x^2 + eps^2))/2`` (``eps/2`` at 0)."""
    return (x + sp.sqrt(x**2 + eps**2)) / 2


#: the piston velocities [m/s] of the spline law's default force points (each side)
SPLINE_VELOCITIES = (0.025, 0.05, 0.1, 0.2, 0.4)


@dataclass(frozen=True)
class SplineDamperLaw:
    """A free-form curve: the forces at fixed velocity points are the parameters.

    On each side (rebound ``v > 0``, bump ``v < 0``, forces given as magnitudes) the curve is
    the piecewise-linear interpolant of ``(0, 0)`` and the points, its corners rounded over
    ``rounding`` times the spacing of the knots around them, extended beyond the last point
    with the last segment's slope; the two sides are blended across zero as in
    :class:`AsymmetricKneeLaw`; every derivative is smooth. Rounding a corner, and the blend,
    move the curve off its points (by 1-8 % of the force with the default rounding where the
    slope changes by a factor of three, more where it changes more: the smooth ramps' tails
    reach every point), so with ``exact`` (the default) the curve is drawn through control
    forces, a fixed linear map of the force points computed once from the velocities, chosen
    so that it passes through every point (to rounding error, 1e-11 of the force; the force
    stays linear in the points; beyond the last point the slope is the last control segment's,
    within about 2 % of the points' last segment). Between the points a rounded corner is a convex combination
    of the control slopes on either side of it: the curve is monotone where they are, which
    held on every random monotone curve whose segment slopes lie within a factor of ten of
    each other (some fail at a factor of thirty, as 5 % of the curves without ``exact`` do);
    look at the curve (``damper-table``) of a fit whose points are that uneven.

    Parameters
    ----------
    velocities : tuple of float
        ``0 < v1 < .. < vm`` [m/s], the same on both sides.
    rebound, bump : tuple
        The force magnitudes [N] at those velocities.
    rounding : float
        Corner rounding as a fraction of the knot spacing.
    exact : bool
        Pass through the points exactly (control forces; see above), or draw the rounded
        curve of the points themselves.
    """

    velocities: tuple
    rebound: tuple
    bump: tuple
    rounding: float = 0.1
    blend: float = BLEND_WIDTH
    exact: bool = True

    def __post_init__(self) -> None:
        v = tuple(float(x) for x in self.velocities)
        if len(v) < 1 or v[0] <= 0 or any(b <= a for a, b in zip(v, v[1:])):
            raise ValueError(f"SplineDamperLaw: velocities {v} must be positive and increasing")
        if len(self.rebound) != len(v) or len(self.bump) != len(v):
            raise ValueError(f"SplineDamperLaw: {len(v)} velocities need {len(v)} rebound and bump forces")
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "rebound", tuple(sp.sympify(f) for f in self.rebound))
        object.__setattr__(self, "bump", tuple(sp.sympify(f) for f in self.bump))

    def _side(self, forces, v):
        knots = (0.0, *self.velocities)
        f = (0, *forces)
        slopes = [(f[i + 1] - f[i]) / (knots[i + 1] - knots[i]) for i in range(len(knots) - 1)]
        out = slopes[0] * v
        for i in range(1, len(slopes)):
            eps = self.rounding * min(knots[i] - knots[i - 1], knots[i + 1] - knots[i])
            # minus its value at v = 0, so that the force vanishes there exactly
            out += (slopes[i] - slopes[i - 1]) * (_smooth_ramp(v - knots[i], eps) - _smooth_ramp(-knots[i], eps))
        return out

    def _curve(self, rebound, bump, v):
        """The rounded, blended curve of the control forces ``rebound`` and ``bump``."""
        return _blend(-self._side(bump, -v), self._side(rebound, v), v, self.blend)

    @functools.cached_property
    def _to_control(self) -> np.ndarray:
        """The linear map from the force points to the control forces whose rounded curve
        passes through the points: the curve is linear in its control forces, its values at the
        2m knots are ``A g``, and ``A^-1`` (close to the identity) is computed once, in floats."""
        m = len(self.velocities)
        knots = [*self.velocities, *(-x for x in self.velocities)]
        A = np.empty((2 * m, 2 * m))
        for j in range(2 * m):
            e = [0.0] * (2 * m)
            e[j] = 1.0
            for i, x in enumerate(knots):
                A[i, j] = float(self._curve(e[:m], e[m:], sp.Float(x)))
        A[m:, :] *= -1.0  # the bump points are magnitudes: the curve at -v is minus the force
        return np.linalg.inv(A)

    def force(self, v: Expr) -> Expr:
        f = [*self.rebound, *self.bump]
        m = len(self.velocities)
        if not self.exact:
            return self._curve(f[:m], f[m:], v)
        Ainv = self._to_control
        g = [sp.Add(*[sp.Float(Ainv[i, k]) * f[k] for k in range(2 * m) if Ainv[i, k] != 0.0]) for i in range(2 * m)]
        return self._curve(g[:m], g[m:], v)

    @property
    def parameters(self) -> tuple[Expr, ...]:
        return (*self.rebound, *self.bump)

    @property
    def parameter_kinds(self) -> tuple[str, ...]:
        return ("force",) * (2 * len(self.velocities))

    @property
    def ordered_pairs(self) -> tuple[tuple[Expr, Expr], ...]:
        return ()

    #: none: the law's parameters are forces, not slopes (its high-speed modal damping is not
    #: reported)
    high_speed_pairs = None


@runtime_checkable
class DamperLaw(Protocol):
    """The protocol every damper law follows.

    What every damper law gives, the bundled ones and a user's own (a frozen dataclass in a
    model file, see the README's "A damper law of your own"); nothing else is ever asked of a
    law, so a new one works in every command.

    A law has :meth:`force`, :attr:`parameters` and :attr:`ordered_pairs` (below), and two
    attributes: ``parameter_kinds``, each entry's quantity kind (``damping`` [N*s/m], ``force``
    [N], ``velocity`` [m/s], ... as in ``damper_casadi.params.KINDS``; entries of kind
    ``damping`` or ``force`` scale the force, :func:`scaling_parameters`), and
    ``high_speed_pairs``, the ``(rest slope, high-speed slope)`` pairs for the modal damping at
    high piston speed (empty where one slope serves both, None where the parameters are not
    slopes).

    Derived from these, the same for every law: the small-signal slope :func:`small_signal_slope`
    (linearisation, root locus, random-road RMS, modal damping), the record a result file keeps
    (:func:`law_record`, for laws :func:`register_damper_law` registers; any law's curve is
    also kept sampled, ``damper_constraints.law_descriptions``) and the dyno table
    (:mod:`damper_casadi.dyno`).
    """

    parameter_kinds: tuple

    def force(self, v: Expr) -> Expr:
        """The force [N] resisting the extension velocity ``v`` [m/s] (positive in rebound)."""
        ...

    @property
    def parameters(self) -> tuple:
        """The law's entries: parameter symbols (or numbers), one kind each in ``parameter_kinds``."""
        ...

    @property
    def ordered_pairs(self) -> tuple:
        """Pairs ``(lo, hi)`` of entries a physical damper keeps ``lo <= hi`` (may be empty)."""
        ...


def check_damper_law(law, where: str = "damper") -> None:
    """Refuse an object that is not a :class:`DamperLaw`, naming what it lacks.

    Raises
    ------
    ParameterError
        A missing ``force``, ``parameters``, ``parameter_kinds`` or ``ordered_pairs``, or
        kinds that do not match the parameters one for one."""
    missing = [a for a in ("force", "parameters", "parameter_kinds", "ordered_pairs") if not hasattr(law, a)]
    if missing or not callable(getattr(law, "force", None)):
        raise ParameterError(f"{where}: {type(law).__name__} is not a damper law: it lacks "
                             f"{', '.join(missing) or 'a callable force(v)'} (see damper_casadi.symbolic.DamperLaw)")
    params, kinds = tuple(law.parameters), tuple(law.parameter_kinds)
    if len(params) != len(kinds) or not all(isinstance(k, str) for k in kinds):
        raise ParameterError(f"{where}: {type(law).__name__}.parameter_kinds must give one kind (a string) for each "
                             f"of its {len(params)} parameters; got {kinds!r}")


def register_damper_law(cls):
    """Class decorator: a damper law of a user's own that result files may record by its
    fields (:func:`law_record`) and rebuild (:func:`law_from_record`) in a process that has
    imported it, as the bundled laws. A frozen dataclass whose fields are parameters (symbols),
    numbers, flags or tuples of those.

    Raises
    ------
    ParameterError
        ``cls`` is not a dataclass, or another law has its name."""
    import dataclasses

    if not dataclasses.is_dataclass(cls):
        raise ParameterError(f"register_damper_law: {cls.__name__} must be a (frozen) dataclass")
    other = DAMPER_LAWS.get(cls.__name__)
    if other is not None and other is not cls and other.__module__ != cls.__module__:
        raise ParameterError(f"register_damper_law: a damper law named {cls.__name__} is registered already "
                             f"(from {other.__module__}); give yours another name")
    DAMPER_LAWS[cls.__name__] = cls
    return cls


def small_signal_slope(law) -> Expr:
    """``dF/dv`` at ``v = 0`` [N*s/m] of any damper law (an expression of its parameters): what
    the linearisation about rest, a root locus, a random-road RMS and the modal damping see.
    A law's parameters of kind ``damping`` or ``force`` scale its force, so they scale this
    slope too (:func:`scaling_parameters`)."""
    v = sp.Symbol("v_small_signal", real=True)
    return sp.expand(sp.diff(law.force(v), v).subs(v, 0))


def scaling_parameters(law) -> tuple[str, ...]:
    """The names of the parameters that scale a law's force (and so its slope at rest): the
    symbols of its entries of kind ``damping`` or ``force``, its knee velocities left alone."""
    names: set[str] = set()
    for expr, kind in zip(law.parameters, law.parameter_kinds):
        if kind in ("damping", "force"):
            names |= {x.name for x in sp.sympify(expr).free_symbols}
    return tuple(sorted(names))


# --- two-point elements ----------------------------------------------------------------


@dataclass(frozen=True)
class Spring:
    """Linear spring between ``a`` (upper) and ``b`` (lower), stiffness ``k`` [N/m], or a
    torsional spring between two angles [rad] (``angular``), stiffness ``k`` [N*m/rad]: an
    anti-roll bar is ``Spring("arb", roll, (zl - zr) / t, karb, angular=True)``.

    ``angular=None`` (the default) infers it: angular when both ends are rotation
    coordinates themselves (an expression does not carry its coordinates' kinds, so a
    spring to an expression of angles says ``angular=True``). Its outputs are then a
    deflection in rad and a torque in N*m, and its stiffness has the kind
    ``torsional_stiffness``.
    """

    name: str
    a: Expr
    b: Expr
    k: Expr
    free_extension: Expr = sp.Integer(0)
    angular: bool | None = None

    def __post_init__(self) -> None:
        # (only a Coordinate still knows its kind: an expression has lost it)
        rot = all(isinstance(e, Coordinate) and e.kind == "rotation" for e in (self.a, self.b))
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))
        object.__setattr__(self, "k", sp.sympify(self.k))
        object.__setattr__(self, "free_extension", sp.sympify(self.free_extension))
        if self.angular is None:
            object.__setattr__(self, "angular", bool(rot))
        elif not isinstance(self.angular, bool):
            raise TypeError(f"Spring '{self.name}': angular must be True, False or None, not {self.angular!r}")

    @property
    def deflection_unit(self) -> str:
        return "rad" if self.angular else "m"

    @property
    def force_unit(self) -> str:
        return "N*m" if self.angular else "N"

    @property
    def extension(self) -> Expr:
        return self.a - self.b

    def potential(self) -> Expr:
        return self.k * (self.extension - self.free_extension) ** 2 / 2

    def force(self) -> Expr:
        """Tension [N] (positive pulls ``a`` and ``b`` together)."""
        return self.k * (self.extension - self.free_extension)


@dataclass(frozen=True)
class Damper:
    """Damper between ``a`` (upper) and ``b`` (lower) with a force law of the
    extension velocity [m/s] (positive in rebound).

    ``motion_ratio`` (an expression of parameters, or None): the real damper's travel per
    unit of this element's extension, where the element is a wheel-referenced damper acting
    through a linkage (the full car's ``MRf`` at the ride height). The real damper's velocity
    is the element's times it and its force the element's divided by it: the dyno table and
    the damper-velocity histograms convert by it. None: the element is the damper itself."""

    name: str
    a: Expr
    b: Expr
    law: DamperLaw
    motion_ratio: Expr | None = None

    def __post_init__(self) -> None:
        check_damper_law(self.law, f"damper '{self.name}'")
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))
        if self.motion_ratio is not None:
            object.__setattr__(self, "motion_ratio", sp.sympify(self.motion_ratio))

    @property
    def extension(self) -> Expr:
        return self.a - self.b

    def ratio_at(self, values) -> float | None:
        """:attr:`motion_ratio` at parameter ``values`` (name -> SI), or None without a linkage."""
        if self.motion_ratio is None:
            return None
        expr = self.motion_ratio
        return float(expr.subs({s: float(values[s.name]) for s in expr.free_symbols if s.name in values}))


@dataclass(frozen=True)
class Inerter:
    """Inerter between ``a`` and ``b``: force ``b * d^2(extension)/dt^2``, inertance
    ``inertance`` [kg]. Enters the kinetic energy as ``b/2 * (d extension/dt)^2``."""

    name: str
    a: Expr
    b: Expr
    inertance: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))
        object.__setattr__(self, "inertance", sp.sympify(self.inertance))

    @property
    def extension(self) -> Expr:
        return self.a - self.b


@dataclass(frozen=True)
class Tyre:
    """Vertical tyre at ``point`` on a road of height ``road`` (an input or expression).

    Deflection ``road - z(point)`` [m] (positive when compressed); load
    ``k_t * deflection`` [N]. With ``liftoff_width`` (a load in N, or None) the load
    becomes ``0.5*(F + sqrt(F^2 + w^2))``: smooth, never negative, within about
    ``w/2`` of the linear load wherever ``|F| >> w``; the tyre then cannot pull.
    """

    name: str
    point: Expr
    road: Expr
    k_t: Expr
    liftoff_width: Expr | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", as_expr(self.point))
        object.__setattr__(self, "road", as_expr(self.road))
        object.__setattr__(self, "k_t", sp.sympify(self.k_t))
        if self.liftoff_width is not None:
            object.__setattr__(self, "liftoff_width", sp.sympify(self.liftoff_width))

    @property
    def deflection(self) -> Expr:
        return self.road - self.point

    def load(self) -> Expr:
        f = self.k_t * self.deflection
        if self.liftoff_width is None:
            return f
        w = self.liftoff_width
        s = sp.sqrt(f**2 + w**2)
        # (f + s)/2 == w^2/(2 (s - f)); each branch is free of cancellation on its side
        return sp.Piecewise(((f + s) / 2, f >= 0), (w**2 / (2 * (s - f)), True))


@dataclass(frozen=True)
class BumpStop:
    """A bump stop and a rebound (droop) stop between ``a`` (upper) and ``b`` (lower).

    A stiffening spring that acts only past a gap, as smooth as the damper knee.

    The compression is ``static_extension - (a - b)``: zero at the static ride height, where the
    extension is ``static_extension`` (a spring carrying its corner's weight is shorter than at
    the coordinates' origin). Past ``bump_gap`` of compression the stop pushes ``a`` and ``b`` apart
    with ``k (c - gap)``; past ``rebound_gap`` of extension the droop stop pulls them together
    likewise. Each ramp is a softplus over ``width`` [m], ``w log(1 + exp(x/w))`` (written
    ``x/2 + w log(2 cosh(x/2w))``): as smooth as the damper's tanh knee, and its tail dies
    exponentially, so a stop 25 widths from the ride height adds 1e-11 of its rate there (a
    square-root ramp's tail would add w^2/4x^2, 0.04 % at 25 widths, and shift the car's modes).
    A packer is a bump stop with a small gap.

    Parameters
    ----------
    name : str
    a, b : Expr
        The ends (the body's corner and the wheel).
    k : Expr
        The stop's rate [N/m] once engaged.
    bump_gap : Expr
        Compression travel before the bump stop engages [m].
    rebound_gap : Expr or None
        Extension travel before the droop stop engages [m] (None: no droop stop).
    width : Expr
        The smoothing width [m].
    static_extension : Expr
        ``a - b`` at the static ride height [m], from which the gaps are measured.
    """

    name: str
    a: Expr
    b: Expr
    k: Expr
    bump_gap: Expr
    rebound_gap: Expr | None = None
    width: Expr = sp.Float(0.001)
    static_extension: Expr = sp.Integer(0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))
        for f in ("k", "bump_gap", "width", "static_extension"):
            object.__setattr__(self, f, sp.sympify(getattr(self, f)))
        if self.rebound_gap is not None:
            object.__setattr__(self, "rebound_gap", sp.sympify(self.rebound_gap))

    @property
    def extension(self) -> Expr:
        """``a - b`` less its static value: zero at the static ride height, positive in droop."""
        return self.a - self.b - self.static_extension

    def _ramp(self, x):
        w = self.width
        return x / 2 + w * sp.log(2 * sp.cosh(x / (2 * w)))

    def bump_force(self) -> Expr:
        """The bump stop's push [N] (positive pushes ``a`` and ``b`` apart)."""
        return self.k * (self._ramp(-self.extension - self.bump_gap) - self._ramp(-self.bump_gap))

    def rebound_force(self) -> Expr:
        """The droop stop's pull [N] (positive pulls ``a`` and ``b`` together)."""
        if self.rebound_gap is None:
            return sp.Integer(0)
        return self.k * (self._ramp(self.extension - self.rebound_gap) - self._ramp(-self.rebound_gap))

    def force(self) -> Expr:
        """Tension [N], as a spring's: positive pulls the ends together.

        Zero at the static ride height: the smoothing's tail there is taken off, so the ride
        height is unchanged."""
        return self.rebound_force() - self.bump_force()


@dataclass(frozen=True)
class Force:
    """External vertical force ``value`` [N] (up positive) acting at ``at``."""

    name: str
    at: Expr
    value: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "at", as_expr(self.at))
        object.__setattr__(self, "value", sp.sympify(self.value))


@dataclass(frozen=True)
class Moment:
    """External moment ``value`` [N*m] about the rotation coordinate ``angle``."""

    name: str
    angle: Expr
    value: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "angle", as_expr(self.angle))
        object.__setattr__(self, "value", sp.sympify(self.value))


@dataclass(frozen=True)
class Gravity:
    """Uniform gravity of ``g`` [m/s^2] acting downwards on every body."""

    g: Expr

    def __post_init__(self) -> None:
        object.__setattr__(self, "g", sp.sympify(self.g))


@dataclass(frozen=True)
class Output:
    """A named output: any expression of coordinates, velocities, accelerations,
    inputs and parameters, with its unit for reports."""

    name: str
    expr: Expr
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "expr", as_expr(self.expr))


#: the damper laws by class name (the bundled ones, and those register_damper_law adds):
#: what a result file's law record may name
DAMPER_LAWS: dict = {cls.__name__: cls for cls in (LinearDamperLaw, KneeDamperLaw, AsymmetricKneeLaw, MultiKneeLaw,
                                             SplineDamperLaw)}

Element = Union[Spring, Damper, Inerter, Tyre, Force, Moment]

__all__ = [
    "AXLES",
    "COORDINATE_ROLES",
    "SIDES",
    "Body",
    "Coordinate",
    "Damper",
    "DamperLaw",
    "Element",
    "check_damper_law",
    "register_damper_law",
    "Force",
    "Gravity",
    "Inerter",
    "KneeDamperLaw",
    "LinearDamperLaw",
    "Moment",
    "Output",
    "Point",
    "Spring",
    "Tyre",
    "as_expr",
    "body_point",
    "symbol",
    "symbols",
]
