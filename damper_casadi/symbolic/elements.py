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

from dataclasses import dataclass
from typing import Union

import sympy as sp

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
    """

    name: str
    kind: str = "translation"
    role: str = "other"
    side: str | None = None
    axle: str | None = None
    description: str = ""

    @property
    def symbol(self) -> sp.Symbol:
        return symbol(self.name)

    @property
    def unit(self) -> str:
        return "rad" if self.kind == "rotation" else "m"

    def _sympy_(self) -> sp.Symbol:  # lets sympify() and arithmetic accept a Coordinate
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
    """

    name: str
    mass: Expr
    z: Expr
    rotations: tuple = ()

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


DamperLaw = Union[LinearDamperLaw, KneeDamperLaw]


# --- two-point elements ----------------------------------------------------------------


@dataclass(frozen=True)
class Spring:
    """Linear spring between ``a`` (upper) and ``b`` (lower), stiffness ``k`` [N/m]
    (or [N*m/rad] between two angles)."""

    name: str
    a: Expr
    b: Expr
    k: Expr
    free_extension: Expr = sp.Integer(0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))
        object.__setattr__(self, "k", sp.sympify(self.k))
        object.__setattr__(self, "free_extension", sp.sympify(self.free_extension))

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
    extension velocity [m/s] (positive in rebound)."""

    name: str
    a: Expr
    b: Expr
    law: DamperLaw

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_expr(self.a))
        object.__setattr__(self, "b", as_expr(self.b))

    @property
    def extension(self) -> Expr:
        return self.a - self.b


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
