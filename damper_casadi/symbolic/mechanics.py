"""A sympy.physics.mechanics system as a damper_casadi topology.

:func:`topology_from_mechanics` reads a :class:`sympy.physics.mechanics.System` -- its
generalised coordinates, bodies (particles and rigid bodies), actuators (``LinearSpring`` and
``LinearDamper`` on a ``LinearPathway``) and loads (uniform gravity, point forces, torques) --
and writes the :class:`~damper_casadi.symbolic.Topology` damper_casadi derives, fits and
exports. ``Model.from_mechanics`` is the front door.

What it takes is what damper_casadi's models are: bodies whose centres move along the vertical
``up`` and which rotate about coordinate axes, elements that act along the vertical. Each of
these is checked, and what does not fit is refused with the body, actuator or load named:

- a body's kinetic energy must equal ``m/2 zdot^2 + sum I_j/2 thetadot_j^2`` of its centre's
  height and its rotation coordinates (checked symbolically against the body's own
  ``kinetic_energy``): a centre that moves sideways, or an angular velocity that couples two
  rotations, is refused;
- a pathway's two points must stay one above the other (their horizontal offset zero), so its
  length is their height difference; the upper point (at the coordinates' zero, with the
  ``values`` given) is the element's ``a``;
- a spring from a body down to a point the inputs move (a road) is a tyre (its load is an
  output, ``<name>.load``); a spring to a fixed point is a spring;
- a damper's law is ``LinearDamperLaw(c)`` unless ``laws`` gives another one for its damping
  symbol (a knee law, for instance, to fit the knee's slopes);
- a dynamic symbol other than a coordinate or speed is an input: in a position it is a height
  [m] (a road), ``ay``, ``ax``, ``az`` are the lap's accelerations [m/s^2]; other inputs of
  forces and torques carry no unit.

Speeds ``u`` are replaced by the coordinates' rates through the system's kinematic
differential equations; constraints (holonomic or not) are refused: damper_casadi's
coordinates are independent.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping

import sympy as sp

from damper_casadi.errors import DamperCasadiError, TopologyError
from damper_casadi.symbolic.elements import (
    COORDINATE_ROLES,
    Body,
    Coordinate,
    Damper,
    DamperLaw,
    Element,
    Force,
    Gravity,
    LinearDamperLaw,
    Moment,
    Output,
    Spring,
    Tyre,
    symbol,
)
from damper_casadi.symbolic.topology import Input, Topology


class MechanicsError(TopologyError):
    """A sympy.physics.mechanics system that damper_casadi cannot take; the one-line message
    names the body, actuator or load and what is allowed."""

    def __init__(self, message: str):
        self.topology_name = "<from_mechanics>"
        self.problems = [message]
        DamperCasadiError.__init__(self, message)


# the inputs of damper_casadi's naming convention (damper_casadi.symbolic.topology.Input)
_INPUT_UNITS = {"ay": "m/s^2", "ax": "m/s^2", "az": "m/s^2", "speed": "m/s"}


def _mechanics():
    try:
        import sympy.physics.mechanics as me
    except ImportError as exc:  # pragma: no cover - part of SymPy since 1.0
        raise MechanicsError(f"from_mechanics needs sympy.physics.mechanics: {exc}") from exc
    if not hasattr(me, "System"):
        raise MechanicsError(f"from_mechanics needs SymPy 1.13 or later (sympy.physics.mechanics.System); "
                            f"this is SymPy {sp.__version__}")
    return me


def _is_dynamic(expr) -> bool:
    from sympy.core.function import AppliedUndef

    t = _time()
    return isinstance(expr, AppliedUndef) and expr.args == (t,)


def _time():
    import sympy.physics.mechanics as me

    return me.dynamicsymbols._t


class _Translator:
    """Expressions of the mechanics system in damper_casadi's symbols (real symbols named
    as the dynamic symbols and parameters; ``name_dot`` for a coordinate's rate)."""

    def __init__(self, system, up) -> None:
        self.system = system
        self.t = _time()
        self.q = [q for q in system.q]
        for q in self.q:
            if not _is_dynamic(q):
                raise MechanicsError(f"from_mechanics: coordinate {q} is not a dynamic symbol of t "
                                    "(sympy.physics.mechanics.dynamicsymbols)")
        names = [q.func.__name__ for q in self.q]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise MechanicsError(f"from_mechanics: coordinate name(s) {', '.join(dup)} used twice")
        self.names = names
        # speeds -> rates of the coordinates, through the kinematic differential equations
        self.u_to_qd: dict = {}
        u = list(system.u)
        if u:
            kdes = list(system.kdes)
            if len(kdes) != len(u):
                raise MechanicsError(f"from_mechanics: {len(u)} speed(s) but {len(kdes)} kinematic differential "
                                    "equation(s); give System.kdes (one per speed, e.g. u - q')")
            sol = sp.solve(kdes, u, dict=True)
            if len(sol) != 1 or set(sol[0]) != set(u):
                raise MechanicsError("from_mechanics: the kinematic differential equations do not give every speed "
                                    "as a function of the coordinates' rates")
            self.u_to_qd = sol[0]
        self.q_sub = {q: symbol(n) for q, n in zip(self.q, names)}
        self.rates = {n: symbol(f"{n}_dot") for n in names}      # damper_casadi's rate symbols
        self.qd_sub = {q.diff(self.t): self.rates[n] for q, n in zip(self.q, names)}
        self.inputs: dict[str, str] = {}        # input name -> unit
        self.up = up

    def expr(self, e, unit: str = "m") -> sp.Expr:
        """A scalar in damper_casadi's symbols; other dynamic symbols become inputs of ``unit``."""
        e = sp.sympify(e)
        if self.u_to_qd:
            e = e.subs(self.u_to_qd)
        e = e.subs(self.qd_sub).subs(self.q_sub)
        for f in sorted(e.atoms(sp.Derivative), key=str):
            raise MechanicsError(f"from_mechanics: {f} appears (a rate of an input or a second derivative); "
                                "damper_casadi's inputs enter without their rates")
        for f in sorted((a for a in e.atoms(sp.Function) if _is_dynamic(a)), key=str):
            name = f.func.__name__
            if name in self.names:
                continue
            self.inputs.setdefault(name, _INPUT_UNITS.get(name, unit))
            e = e.subs(f, symbol(name))
        # every other symbol as damper_casadi's real symbol of the same name
        return e.subs({s: symbol(s.name) for s in e.free_symbols if s != self.t and not s.is_real})

    def coords_in(self, e) -> set[str]:
        return {s.name for s in sp.sympify(e).free_symbols} & set(self.names)

    def inputs_in(self, e) -> set[str]:
        """The inputs (translated dynamic symbols) an expression depends on."""
        return {s.name for s in sp.sympify(e).free_symbols} & set(self.inputs)

    def axes(self, body_frame, frame) -> dict:
        """Each coordinate's axis in ``body_frame``'s angular velocity in ``frame``:
        ``{name: d omega / d (name)_dot}`` (3-vectors in ``frame``), the coordinates that turn it."""
        w = [self.expr(c) for c in body_frame.ang_vel_in(frame).to_matrix(frame)]
        out = {}
        for n in self.names:
            axis = sp.Matrix([sp.diff(c, self.rates[n]) for c in w])
            if axis != sp.zeros(3, 1):
                out[n] = axis
        return out


def _vertical_force(force, up):
    """A force's component along ``up``, or None where it has a horizontal part."""
    fz = force.dot(up)
    return fz if sp.simplify((force - fz * up).magnitude()) == 0 else None


def _vertical(tr: _Translator, point, origin, frame, what: str):
    """A point's height along ``up`` and a check that it moves only along it."""
    r = point.pos_from(origin)
    z = r.dot(tr.up)
    side = (r - z * tr.up).to_matrix(frame)
    side = [tr.expr(c) for c in side]
    moving = [c for c in side if tr.coords_in(c) or tr.inputs_in(c)]
    if moving:
        raise MechanicsError(f"from_mechanics: {what} moves sideways ({point.name}'s horizontal position "
                            f"{sp.sstr(moving[0])}); damper_casadi's models move along the vertical 'up' only")
    return tr.expr(z), [sp.simplify(c) for c in side]


def _static(expr, values: Mapping[str, float]):
    """The value at the coordinates' and inputs' zero with ``values``, or None if not a number."""
    expr = sp.sympify(expr)
    v = expr.subs({s: values[s.name] for s in expr.free_symbols if s.name in values})
    v = v.subs({s: 0 for s in v.free_symbols})
    try:
        return float(v)
    except TypeError:
        return None


def topology_from_mechanics(system, name: str, *, up=None, coordinates: Mapping | None = None,
                            laws: Mapping[str, DamperLaw] | None = None, names: Mapping[str, str] | None = None,
                            outputs=(), values: Mapping[str, float] | None = None, elements=(),
                            liftoff_width=None, description: str = "") -> tuple[Topology, dict[str, str]]:
    """A :class:`Topology` of a ``sympy.physics.mechanics.System``, and the kind of each
    parameter that only the mechanics side names (a spring's equilibrium length: ``length``).

    Parameters
    ----------
    system : sympy.physics.mechanics.System
        Coordinates ``q`` (with speeds ``u`` and ``kdes``, or none), bodies, actuators
        (``LinearSpring``, ``LinearDamper`` on ``LinearPathway``) and loads.
    name : str
        The topology's name.
    up : sympy.physics.vector.Vector, optional
        The vertical, a unit vector fixed in ``system.frame`` (default: its ``z``).
    coordinates : mapping of str to str or Coordinate, optional
        A coordinate's role (``"heave"``, ``"wheel"``, ...) or the whole
        :class:`Coordinate` (side, axle, description), by the dynamic symbol's name.
        Default: ``other``; the kind is ``rotation`` where the coordinate's rate turns a
        body, ``translation`` otherwise.
    laws : mapping of str to DamperLaw, optional
        A damper law by the name of the ``LinearDamper``'s damping symbol (default
        ``LinearDamperLaw(c)``).
    names : mapping of str to str, optional
        An element's name by the name of its stiffness or damping symbol (default
        ``spring_<k>``, ``tyre_<k>``, ``damper_<c>``); names the outputs
        (``<name>.load``, ``<name>.velocity``).
    outputs : tuple of Output
        Extra outputs, in damper_casadi's symbols (``accel_symbol(coordinate)``).
    values : mapping of str to float, optional
        SI values of parameters, used only to tell a pathway's upper point.
    elements : tuple, optional
        damper_casadi elements added as they are (an :class:`Inerter`, which
        sympy.physics.mechanics has no actuator for), written in damper_casadi's symbols:
        ``symbol("x1")`` for the coordinate ``x1(t)``.
    liftoff_width : expression, optional
        Every tyre's lift-off width [N] (a symbol such as ``liftoff_width``, or a number): the
        tyres then cannot pull (:class:`Tyre`); default linear tyres.
    description : str
    """
    me = _mechanics()
    frame, origin, up = _checked_system(me, system, up)
    values = {k: float(v) for k, v in (values or {}).items() if isinstance(v, (int, float))}
    tr = _Translator(system, up)
    laws, names, coordinates = dict(laws or {}), dict(names or {}), dict(coordinates or {})
    unknown = sorted(set(coordinates) - set(tr.names))
    if unknown:
        raise MechanicsError(f"from_mechanics: coordinates= names {', '.join(unknown)}, not a coordinate of the "
                            f"system ({', '.join(tr.names)})")
    bodies, rotating = _bodies(me, tr, system, origin, frame)
    coords = _coordinates(tr, rotating, coordinates)
    namer = _Namer(names)
    kinds: dict[str, str] = {}
    built = [_actuator(tr, act, origin, frame, values, laws, namer, kinds, liftoff_width) for act in system.actuators]
    unused = sorted(set(laws) - {a.damping.name for a in system.actuators
                                 if type(a).__name__ == "LinearDamper" and isinstance(a.damping, sp.Symbol)})
    if unused:
        raise MechanicsError(f"from_mechanics: laws= names {', '.join(unused)}, the damping symbol of no LinearDamper")
    gravity, loads = _loads(me, tr, system, origin, frame, up)
    built += loads
    for o in outputs:
        if not isinstance(o, Output):
            raise MechanicsError(f"from_mechanics: outputs holds {o!r}, not an Output")
    allowed = typing.get_args(Element)
    for e in elements:
        if not isinstance(e, allowed):
            raise MechanicsError(f"from_mechanics: elements holds {e!r}; allowed: "
                                 f"{', '.join(c.__name__ for c in allowed)}")
        if e.name in namer.used:
            raise MechanicsError(f"from_mechanics: elements: the name {e.name!r} is an actuator's already")
    built += list(elements)
    inputs = tuple(Input(n, unit, "an input of the mechanics system") for n, unit in tr.inputs.items())
    topology = Topology(name, coordinates=tuple(coords), bodies=tuple(bodies), elements=tuple(built),
                        inputs=inputs, gravity=gravity, outputs=tuple(outputs),
                        description=description or f"from a sympy.physics.mechanics System ({len(coords)} coordinates)")
    return topology.validate(), kinds


def _checked_system(me, system, up):
    """The system's frame, fixed point and vertical, refused where damper_casadi cannot take it
    (constraints, no coordinates, a vertical that is not a fixed unit vector)."""
    if not isinstance(system, me.System):
        raise MechanicsError(f"from_mechanics: expected a sympy.physics.mechanics.System, got {type(system).__name__}")
    for what in ("holonomic_constraints", "nonholonomic_constraints"):
        if len(getattr(system, what)):
            raise MechanicsError(f"from_mechanics: the system has {what.replace('_', ' ')}; damper_casadi's "
                                "coordinates are independent (eliminate the constraint into the coordinates)")
    if len(system.q) == 0:
        raise MechanicsError("from_mechanics: the system has no coordinates (System.q_ind)")
    frame, origin = system.frame, system.fixed_point
    up = frame.z if up is None else up
    if not isinstance(up, me.Vector) or sp.simplify(up.magnitude() - 1) != 0 or up.dt(frame) != 0:
        raise MechanicsError(f"from_mechanics: up = {up!r} must be a unit vector fixed in the system's frame")
    return frame, origin, up


def _bodies(me, tr, system, origin, frame) -> tuple:
    """Each body's centre height and rotations, checked against its kinetic energy:
    ``(bodies, the coordinates that turn a body)``."""
    rates = tr.rates
    rotating: set[str] = set()
    bodies = []
    for b in system.bodies:
        z, _ = _vertical(tr, b.masscenter, origin, frame, f"body '{b.name}'")
        mass = tr.expr(b.mass)
        rotations = []
        if isinstance(b, me.RigidBody):
            inertia = b.central_inertia.to_matrix(frame).applyfunc(tr.expr)
            for n, axis in tr.axes(b.frame, frame).items():
                rotating.add(n)
                rotations.append((symbol(n), sp.simplify((axis.T * inertia * axis)[0])))
        zd = sum(sp.diff(z, symbol(n)) * rates[n] for n in tr.names)
        ours = mass * zd**2 / 2 + sum(i * rates[a.name] ** 2 / 2 for a, i in rotations)
        theirs = tr.expr(b.kinetic_energy(frame))
        if sp.simplify(sp.expand(ours - theirs)) != 0:
            raise MechanicsError(
                f"from_mechanics: body '{b.name}': its kinetic energy {sp.sstr(sp.simplify(theirs))} is not "
                f"m/2 zdot^2 + I/2 thetadot^2 of its centre's height and its rotation coordinates "
                f"({sp.sstr(sp.simplify(ours))}); damper_casadi's bodies move vertically and rotate about "
                "coordinate axes one at a time")
        bodies.append(Body(b.name, mass, z, tuple(rotations)))
    return bodies, rotating


def _coordinates(tr, rotating: set, coordinates: dict) -> list:
    """The system's coordinates as :class:`Coordinate`: a rotation where it turns a body, its
    role (or whole Coordinate) from ``coordinates``."""
    coords = []
    for n in tr.names:
        kind = "rotation" if n in rotating else "translation"
        c = coordinates.get(n, "other")
        if isinstance(c, Coordinate):
            if c.name != n:
                raise MechanicsError(f"from_mechanics: coordinates[{n!r}] is named {c.name!r}")
            if c.kind != kind:
                raise MechanicsError(f"from_mechanics: coordinates[{n!r}] has kind {c.kind!r}, but the system's "
                                    f"{n} is a {kind}")
        elif c in COORDINATE_ROLES:
            c = Coordinate(n, kind=kind, role=c)
        else:
            raise MechanicsError(f"from_mechanics: coordinates[{n!r}] = {c!r}; give a role "
                                f"({', '.join(COORDINATE_ROLES)}) or a Coordinate")
        coords.append(c)
    return coords


class _Namer:
    """Element names: ``names[symbol]`` or ``<kind>_<symbol>``, each once (``_2``, ``_3`` after)."""

    def __init__(self, names: dict) -> None:
        self.names = names
        self.used: set[str] = set()

    def __call__(self, kind: str, param) -> str:
        key = param.name if isinstance(param, sp.Symbol) else None
        base = self.names[key] if key is not None and key in self.names else (f"{kind}_{key}" if key else kind)
        out, i = base, 2
        while out in self.used:
            out, i = f"{base}_{i}", i + 1
        self.used.add(out)
        return out


def _actuator(tr, act, origin, frame, values, laws, namer, kinds, liftoff_width):
    """One ``LinearSpring`` (a spring, or a tyre where its lower point is the road) or
    ``LinearDamper`` on a vertical ``LinearPathway``, as a damper_casadi element."""
    kind = type(act).__name__
    if kind not in ("LinearSpring", "LinearDamper"):
        raise MechanicsError(f"from_mechanics: actuator {act} ({kind}) is not supported; allowed: LinearSpring, "
                            "LinearDamper (on a LinearPathway); an inerter is added as a damper_casadi element "
                            "(elements=), tyres that lift off with liftoff_width=")
    path = act.pathway
    if type(path).__name__ != "LinearPathway" or len(path.attachments) != 2:
        raise MechanicsError(f"from_mechanics: {act}: only a LinearPathway between two points is supported")
    pa, pb = path.attachments
    za, side_a = _vertical(tr, pa, origin, frame, f"{kind} {act}")
    zb, side_b = _vertical(tr, pb, origin, frame, f"{kind} {act}")
    if any(sp.simplify(x - y) != 0 for x, y in zip(side_a, side_b)):
        raise MechanicsError(f"from_mechanics: {act}: {pa.name} and {pb.name} are not one above the other; "
                            "damper_casadi's elements act along the vertical")
    d = _static(za - zb, values)
    if d is not None and d < 0:
        (pa, za), (pb, zb) = (pb, zb), (pa, za)
    ground = not tr.coords_in(zb)
    if not tr.coords_in(za) and ground:
        raise MechanicsError(f"from_mechanics: {act} joins two points that no coordinate moves")
    road = ground and bool(tr.inputs_in(zb))
    if kind == "LinearSpring":
        k = tr.expr(act.stiffness)
        free = tr.expr(act.equilibrium_length)
        if isinstance(act.equilibrium_length, sp.Symbol):
            kinds.setdefault(act.equilibrium_length.name, "length")
        if road:
            # down to a point the inputs move (the road): a tyre, deflection road - (point - free length)
            lw = None if liftoff_width is None else tr.expr(liftoff_width)
            return Tyre(namer("tyre", act.stiffness), za - free, zb, k, liftoff_width=lw)
        if not tr.coords_in(za):
            raise MechanicsError(f"from_mechanics: {act}: the upper point {pa.name} is moved by no coordinate "
                                "(a spring hanging from a moving input is not supported)")
        return Spring(namer("spring", act.stiffness), za, zb, k, free_extension=free)
    c = act.damping
    if road:
        raise MechanicsError(f"from_mechanics: {act}: a damper to a point the inputs move needs the inputs' "
                            "rates, which damper_casadi's inputs do not have")
    key = c.name if isinstance(c, sp.Symbol) else None
    law = laws[key] if key is not None and key in laws else LinearDamperLaw(tr.expr(c))
    if law is None or not isinstance(law, DamperLaw):
        raise MechanicsError(f"from_mechanics: laws[{key!r}] is not a damper law (see "
                             f"damper_casadi.symbolic.DamperLaw)")
    return Damper(namer("damper", c), za, zb, law)


def _loads(me, tr, system, origin, frame, up) -> tuple:
    """Uniform gravity (the same vertical acceleration on every body's centre), and every other
    load as a vertical :class:`Force` or a :class:`Moment` about each coordinate's axis:
    ``(gravity or None, elements)``."""
    gravity, g_values, rest = None, {}, []
    centres = {b.masscenter: b for b in system.bodies}
    for load in system.loads:
        if isinstance(load, me.Force) and load.point in centres:
            b = centres[load.point]
            fz = _vertical_force(load.force, up)
            if fz is not None and b.mass != 0:
                g = sp.simplify(-fz / b.mass)
                if not tr.coords_in(tr.expr(g)) and not tr.inputs_in(tr.expr(g)):
                    g_values[b.name] = g
                    continue
        rest.append(load)
    if g_values:
        gs = set(g_values.values())
        if len(gs) == 1 and len(g_values) == len(system.bodies):
            gravity = Gravity(tr.expr(gs.pop()))
        else:   # not uniform: each as the force it is
            rest = list(system.loads)
    built: list = []
    for i, load in enumerate(rest, 1):
        if isinstance(load, me.Force):
            fz = _vertical_force(load.force, up)
            if fz is None:
                raise MechanicsError(f"from_mechanics: load {load}: a force with a horizontal part; damper_casadi's "
                                    "models take vertical forces only")
            at, _ = _vertical(tr, load.point, origin, frame, f"load {load}")
            built.append(Force(f"force_{i}", at, tr.expr(fz, unit="")))
        elif isinstance(load, me.Torque):
            tm = sp.Matrix([tr.expr(c, unit="") for c in load.torque.to_matrix(frame)])
            done = False
            for n, axis in tr.axes(load.frame, frame).items():
                gen = sp.simplify((axis.T * tm)[0])
                if gen != 0:
                    built.append(Moment(f"moment_{i}_{n}", symbol(n), gen))
                    done = True
            if not done:
                raise MechanicsError(f"from_mechanics: load {load}: a torque on a frame no coordinate turns")
        else:  # pragma: no cover - System.loads holds Force and Torque only
            raise MechanicsError(f"from_mechanics: load {load!r} is not a Force or a Torque")
    return gravity, built
