"""A suspension topology: coordinates, bodies, elements, inputs and outputs.

A :class:`Topology` is a frozen description. :meth:`Topology.validate` collects every
problem it can find and raises one :class:`~damper_casadi.errors.TopologyError` listing
them all; :func:`damper_casadi.symbolic.derive` validates before deriving.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import sympy as sp

from damper_casadi.errors import TopologyError
from damper_casadi.symbolic.elements import (
    AXLES,
    COORDINATE_ROLES,
    SIDES,
    Body,
    BumpStop,
    Coordinate,
    Damper,
    Force,
    Gravity,
    Inerter,
    Moment,
    Output,
    Spring,
    Tyre,
    symbol,
)


@dataclass(frozen=True)
class Input:
    """A named time-varying input (a road height [m], an acceleration [m/s^2], ...).

    The name says what drives it in a simulation or a fit: ``ay``, ``ax``, ``az`` are the
    lap's lateral (to the left), longitudinal (forward) and vertical accelerations
    [m/s^2]; ``road_<corner>`` (``lf``, ``lr``, ``rr``, ``rf``, ``l``, ``r``) and ``y`` the
    road height [m] under that wheel (``y``: ``lf``). Any other name is mapped explicitly:
    a problem file's ``[inputs] my_road = "road.lf"`` (or ``"lap.ay"``, or a constant such
    as ``"0 m"``), ``inputs=`` in Python; see :mod:`damper_casadi.inputs.inputmap`. The
    ``unit`` is checked against a constant's unit.
    """

    name: str
    unit: str = ""
    description: str = ""

    @property
    def symbol(self) -> sp.Symbol:
        return symbol(self.name)

    def _sympy_(self) -> sp.Symbol:
        return self.symbol


def rate_symbol(c: Coordinate) -> sp.Symbol:
    """The symbol of a coordinate's velocity, ``<name>_dot``."""
    return symbol(f"{c.name}_dot")


def accel_symbol(c: Coordinate) -> sp.Symbol:
    """The symbol of a coordinate's acceleration, ``<name>_ddot``."""
    return symbol(f"{c.name}_ddot")


def _free(expr) -> set[sp.Symbol]:
    return set(sp.sympify(expr).free_symbols)


@dataclass(frozen=True)
class Topology:
    """A suspension topology.

    Parameters
    ----------
    name : str
        Model name used in messages and reports.
    coordinates : tuple of Coordinate
        Generalised coordinates, in state order.
    bodies : tuple of Body
        Masses and inertias.
    elements : tuple
        Springs, dampers, inerters, tyres, forces and moments.
    inputs : tuple of Input or str
        Time-varying inputs in input-vector order.
    gravity : Gravity or None
        Gravity acting on every body.
    outputs : tuple of Output
        Extra named outputs (tyre loads, damper velocities and forces, spring
        deflections are added automatically).
    parameters : tuple of sympy.Symbol or None
        Parameter-vector order. ``None`` collects every other symbol, sorted by name;
        given explicitly, any undeclared symbol is reported by :meth:`validate`.
    description : str
        Free text.
    """

    name: str
    coordinates: tuple
    bodies: tuple = ()
    elements: tuple = ()
    inputs: tuple = ()
    gravity: Gravity | None = None
    outputs: tuple = ()
    parameters: tuple | None = None
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "coordinates", tuple(self.coordinates))
        object.__setattr__(self, "bodies", tuple(self.bodies))
        object.__setattr__(self, "elements", tuple(self.elements))
        object.__setattr__(
            self,
            "inputs",
            tuple(i if isinstance(i, Input) else Input(str(i)) for i in self.inputs),
        )
        object.__setattr__(self, "outputs", tuple(self.outputs))
        if self.parameters is not None:
            object.__setattr__(self, "parameters", tuple(self.parameters))

    # --- symbol sets ---------------------------------------------------------------

    @property
    def q(self) -> tuple[sp.Symbol, ...]:
        return tuple(c.symbol for c in self.coordinates)

    @property
    def qd(self) -> tuple[sp.Symbol, ...]:
        return tuple(rate_symbol(c) for c in self.coordinates)

    @property
    def qdd(self) -> tuple[sp.Symbol, ...]:
        return tuple(accel_symbol(c) for c in self.coordinates)

    @property
    def u(self) -> tuple[sp.Symbol, ...]:
        return tuple(i.symbol for i in self.inputs)

    @property
    def free_coordinates(self) -> tuple[int, ...]:
        """Indices of the coordinates no spring holds (``Coordinate.held`` False)."""
        return tuple(i for i, c in enumerate(self.coordinates) if not c.held)

    def _model_expressions(self) -> list[tuple[str, sp.Expr]]:
        """(owner description, expression) for every expression of the model proper."""
        out: list[tuple[str, sp.Expr]] = []
        for b in self.bodies:
            out.append((f"body '{b.name}'", b.mass))
            out.append((f"body '{b.name}'", b.z))
            for a, i in b.rotations:
                out.append((f"body '{b.name}'", a))
                out.append((f"body '{b.name}'", i))
        for e in self.elements:
            d = f"{type(e).__name__.lower()} '{e.name}'"
            if isinstance(e, (Spring,)):
                out += [(d, e.a), (d, e.b), (d, e.k), (d, e.free_extension)]
            elif isinstance(e, Damper):
                out += [(d, e.a), (d, e.b)] + [(d, p) for p in e.law.parameters]
            elif isinstance(e, Inerter):
                out += [(d, e.a), (d, e.b), (d, e.inertance)]
            elif isinstance(e, BumpStop):
                out += [(d, e.a), (d, e.b), (d, e.k), (d, e.bump_gap), (d, e.width), (d, e.static_extension)]
                if e.rebound_gap is not None:
                    out.append((d, e.rebound_gap))
            elif isinstance(e, Tyre):
                out += [(d, e.point), (d, e.road), (d, e.k_t)]
                if e.liftoff_width is not None:
                    out.append((d, e.liftoff_width))
            elif isinstance(e, Force):
                out += [(d, e.at), (d, e.value)]
            elif isinstance(e, Moment):
                out += [(d, e.angle), (d, e.value)]
        if self.gravity is not None:
            out.append(("gravity", self.gravity.g))
        return out

    @property
    def parameter_symbols(self) -> tuple[sp.Symbol, ...]:
        """Parameter-vector order (declared, or every other symbol sorted by name)."""
        if self.parameters is not None:
            return tuple(self.parameters)
        known = set(self.q) | set(self.qd) | set(self.qdd) | set(self.u)
        found: set[sp.Symbol] = set()
        for _, e in self._model_expressions():
            found |= _free(e) - known
        for o in self.outputs:
            found |= _free(o.expr) - known
        return tuple(sorted(found, key=lambda s: s.name))

    def parameter_roles(self) -> dict[str, str]:
        """Each parameter's quantity kind, read from where it appears.

        The quantity kind each parameter plays, read from where it appears (not from its
        name): ``damping`` and ``velocity`` from damper laws' own parameter lists,
        ``inertance`` from inerters, ``stiffness`` from springs and tyres, ``mass`` and
        ``inertia`` from bodies, ``force`` from tyre lift-off widths, ``acceleration`` from
        gravity. A parameter that appears only inside other expressions (a track width in a
        point's position, a CG height in a moment) gets no role here; give it a
        ``ParamSpec``. A parameter playing two roles keeps the first found, in the order
        above.

        An entry counts when the element's expression is the symbol or a constant
        multiple of it (``2*c`` for two merged corners); the symbols of compound
        expressions (``c*(1 + r)``) are not assigned.
        """
        found: list[tuple[sp.Expr, str]] = []
        for e in self.elements:
            if isinstance(e, Damper):
                found += list(zip(e.law.parameters, e.law.parameter_kinds))
        found += [(e.inertance, "inertance") for e in self.elements if isinstance(e, Inerter)]
        found += [(e.k, "torsional_stiffness" if e.angular else "stiffness") for e in self.elements
                  if isinstance(e, Spring)]
        found += [(e.k_t, "stiffness") for e in self.elements if isinstance(e, Tyre)]
        found += [(e.k, "stiffness") for e in self.elements if isinstance(e, BumpStop)]
        found += [(x, "length") for e in self.elements if isinstance(e, BumpStop)
                  for x in (e.bump_gap, e.rebound_gap, e.width) if x is not None]
        for b in self.bodies:
            found.append((b.mass, "mass"))
            found += [(i, "inertia") for _, i in b.rotations]
        found += [(e.liftoff_width, "force") for e in self.elements if isinstance(e, Tyre) and e.liftoff_width is not None]
        if self.gravity is not None:
            found.append((self.gravity.g, "acceleration"))
        roles: dict[str, str] = {}
        for expr, kind in found:
            sym = _scaled_symbol(expr)
            if sym is not None and sym.name not in roles:
                roles[sym.name] = kind
        return roles

    def ordered_parameter_pairs(self) -> tuple[tuple[str, str], ...]:
        """Parameter-name pairs ``(lo, hi)`` the damper laws keep ordered.

        ``(lo, hi)`` parameter-name pairs that the damper laws keep ``lo <= hi``
        (a knee's ``c2 <= c1``), each pair once."""
        pairs: list[tuple[str, str]] = []
        for e in self.elements:
            if isinstance(e, Damper):
                for lo, hi in e.law.ordered_pairs:
                    a, b = _scaled_symbol(lo), _scaled_symbol(hi)
                    if a is not None and b is not None and (a.name, b.name) not in pairs:
                        pairs.append((a.name, b.name))
        return tuple(pairs)

    # --- validation -------------------------------------------------------------------

    def problems(self) -> list[str]:
        """Every problem found, as sentences; empty when the topology is valid."""
        probs: list[str] = []
        if not self.coordinates:
            probs.append("it has no coordinates")
        coords = [c for c in self.coordinates if isinstance(c, Coordinate)]
        probs += self._coordinate_problems(coords)
        probs += self._name_problems(coords)
        type_probs = self._type_problems()
        probs += type_probs
        if type_probs or len(coords) < len(self.coordinates):
            return probs  # objects of the wrong type make the checks below meaningless
        probs += self._symbol_problems()
        probs += self._placement_problems()
        probs += self._massless_problems(coords)
        return probs

    def _coordinate_problems(self, coords) -> list[str]:
        """Each coordinate's type, kind, role, side and axle."""
        probs = [f"coordinate {c!r} is not a Coordinate" for c in self.coordinates if not isinstance(c, Coordinate)]
        for c in coords:
            if c.kind not in ("translation", "rotation"):
                probs.append(f"coordinate '{c.name}' has kind {c.kind!r}; allowed: 'translation', 'rotation'")
            if c.role not in COORDINATE_ROLES:
                probs.append(f"coordinate '{c.name}' has role {c.role!r}; allowed: {', '.join(COORDINATE_ROLES)}")
            if c.side not in SIDES:
                probs.append(f"coordinate '{c.name}' has side {c.side!r}; allowed: 'left', 'right', None")
            if c.axle not in AXLES:
                probs.append(f"coordinate '{c.name}' has axle {c.axle!r}; allowed: 'front', 'rear', None")
        return probs

    def _name_problems(self, coords) -> list[str]:
        """Names used twice, and names that are not ASCII identifiers (they reach generated C
        and CasADi's function names)."""
        probs: list[str] = []

        def dups(kind: str, names: list[str]) -> None:
            for n, k in Counter(names).items():
                if k > 1:
                    probs.append(f"{kind} name '{n}' is used {k} times")

        dups("coordinate", [c.name for c in coords])
        dups("input", [i.name for i in self.inputs])
        def name(o) -> str:
            return o.name if hasattr(o, "name") else repr(o)   # (a repr of SymPy expressions is slow)

        dups("body/element", [name(b) for b in self.bodies] + [name(e) for e in self.elements])
        dups("output", [name(o) for o in self.outputs])
        sym_names = [c.name for c in coords] + [i.name for i in self.inputs]
        sym_names += [f"{c.name}_dot" for c in coords] + [f"{c.name}_ddot" for c in coords]
        dups("symbol (coordinate, its _dot/_ddot, or input)", sym_names)
        for kind, objs in (("coordinate", coords), ("input", self.inputs), ("body", self.bodies),
                           ("element", self.elements), ("output", self.outputs)):
            for o in objs:
                n = getattr(o, "name", None)
                if isinstance(n, str) and not _NAME.fullmatch(n):
                    probs.append(f"{kind} name {n!r} is not allowed: use ASCII letters, digits and '_', starting "
                                 f"with a letter (it names generated functions and C symbols)")
        return probs

    def _type_problems(self) -> list[str]:
        """Bodies, elements and outputs of the wrong type (a coordinate's is said with the coordinates)."""
        probs = [f"{b!r} in bodies is not a Body" for b in self.bodies if not isinstance(b, Body)]
        probs += [f"{e!r} in elements is not a Spring, Damper, Inerter, BumpStop, Tyre, Force or Moment"
                  for e in self.elements if not isinstance(e, (Spring, Damper, Inerter, BumpStop, Tyre, Force, Moment))]
        probs += [f"{o!r} in outputs is not an Output" for o in self.outputs if not isinstance(o, Output)]
        return probs

    def _symbol_problems(self) -> list[str]:
        """Positions and parameters that use velocities, and symbols nobody declared."""
        probs = []
        q, u, rates, params = set(self.q), set(self.u), set(self.qd) | set(self.qdd), set(self.parameter_symbols)
        for owner, expr in self._model_expressions():
            fs = _free(expr)
            bad = fs & rates
            if bad:
                probs.append(f"{owner} uses velocity/acceleration symbol(s) {_names(bad)}; "
                             "positions and parameters depend on coordinates, inputs and parameters only")
            unknown = fs - q - u - rates - params
            if unknown:
                probs.append(f"{owner} uses {_names(unknown)}, which is not a coordinate, input or "
                             "declared parameter of this topology")
        for o in self.outputs:
            unknown = _free(o.expr) - q - u - rates - params
            if unknown:
                probs.append(f"output '{o.name}' uses {_names(unknown)}, which is not a coordinate, "
                             "velocity, acceleration, input or declared parameter")
        return probs

    def _placement_problems(self) -> list[str]:
        """Bodies and elements whose positions do not move with the coordinates as they must."""
        probs = []
        q, u, params = set(self.q), set(self.u), set(self.parameter_symbols)
        for b in self.bodies:
            if not (_free(b.z) & q) and not any(_free(a) & q for a, _ in b.rotations):
                probs.append(f"body '{b.name}' does not move with any coordinate")
            if (_free(b.z) | set().union(*[_free(a) for a, _ in b.rotations])) & u:
                probs.append(f"body '{b.name}' position depends on an input; a body moves with coordinates only")
        for e in self.elements:
            probs += _element_problems(e, q, u, params, self.inputs)
        return probs

    def _massless_problems(self, coords) -> list[str]:
        """Coordinates with neither mass nor inertance (the mass matrix would be singular)."""
        probs = []
        for c in coords:
            s = c.symbol
            has = any(sp.diff(b.z, s) != 0 or any(sp.diff(a, s) != 0 for a, _ in b.rotations) for b in self.bodies)
            has = has or any(isinstance(e, Inerter) and sp.diff(e.extension, s) != 0 for e in self.elements)
            if not has:
                probs.append(f"coordinate '{c.name}' has neither mass nor inertance (a massless node): "
                             "attach a Body to it or an Inerter across it; the mass matrix would be singular")
        return probs

    def validate(self) -> "Topology":
        """Raise :class:`TopologyError` listing every problem; return self when valid."""
        probs = self.problems()
        if probs:
            raise TopologyError(self.name, probs)
        return self

    def coordinate(self, name: str) -> Coordinate:
        """The coordinate named ``name`` (None when the topology has none of that name).

        Parameters
        ----------
        name : str
            A coordinate's name (``zs``, ``phi``, ...).
        """
        for c in self.coordinates:
            if c.name == name:
                return c
        raise KeyError(name)


_NAME = __import__("re").compile(r"[A-Za-z][A-Za-z0-9_]*")


def _scaled_symbol(expr) -> sp.Symbol | None:
    """The symbol of ``expr`` when it is a symbol or a positive constant times one."""
    if isinstance(expr, sp.Symbol):
        return expr
    if isinstance(expr, sp.Mul):
        coeff, rest = expr.as_coeff_Mul()
        if isinstance(rest, sp.Symbol) and coeff.is_number and coeff > 0:
            return rest
    return None


def _names(syms) -> str:
    return ", ".join(f"'{s}'" for s in sorted(syms, key=str))


def _element_problems(e, q: set, u: set, params: set, inputs) -> list[str]:
    """An element whose ends do not move with the coordinates, join a point to itself, move
    with an input where a velocity element cannot, or (a tyre) stand on something not an input."""
    probs = []
    kind = type(e).__name__.lower()
    if isinstance(e, (Spring, Damper, Inerter, BumpStop)):
        if not (_free(e.a) | _free(e.b)) & q:
            probs.append(f"{kind} '{e.name}' is dangling: neither end moves with a coordinate")
        elif sp.expand(sp.sympify(e.a) - sp.sympify(e.b)) == 0:
            probs.append(f"{kind} '{e.name}' joins a point to itself: its two ends are the same ({e.a}), so it "
                         f"never stretches")
    if isinstance(e, (Damper, Inerter)) and (_free(e.a) | _free(e.b)) & u:
        probs.append(f"{kind} '{e.name}' has an end that moves with an input; its velocity would need the input's "
                     "rate, which is not an input: connect dampers and inerters between bodies, or to fixed ground")
    if isinstance(e, Tyre):
        if not (_free(e.point) & q):
            probs.append(f"tyre '{e.name}' is dangling: its point does not move with a coordinate")
        road_syms = _free(e.road) - params
        if isinstance(e.road, sp.Symbol) and e.road not in u:
            probs.append(f"tyre '{e.name}' road '{e.road}' is not a declared input "
                         f"(inputs: {', '.join(i.name for i in inputs) or 'none'})")
        elif road_syms - u:
            probs.append(f"tyre '{e.name}' road depends on {_names(road_syms - u)}, which is not an input")
    if isinstance(e, Force) and not (_free(e.at) & q):
        probs.append(f"force '{e.name}' acts at a point that does not move with a coordinate")
    if isinstance(e, Moment) and not (_free(e.angle) & q):
        probs.append(f"moment '{e.name}' acts about an angle that is not a coordinate expression")
    return probs
