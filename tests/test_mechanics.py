"""Model.from_mechanics: a sympy.physics.mechanics System fitted and exported as any model.

The quarter car and the roll model built with sympy.physics.mechanics (particles, a rigid
body, LinearSpring and LinearDamper on LinearPathways, uniform gravity, a torque) give the
bundled models' linear matrices and modes; the converted topology's equations of motion equal
sympy.physics.mechanics' own (Kane's method through System.form_eoms) at a state away from
equilibrium; a knee law replaces a LinearDamper and is fitted and exported; what cannot be
taken (a body moving sideways, a coupled rotation, a damper to the road, an unsupported
actuator, constraints) is refused naming it.
"""

import json

import numpy as np
import pytest
import sympy as sp
import sympy.physics.mechanics as me

from damper_casadi import Model, TopologyError

T = me.dynamicsymbols._t


def quarter_car(damping=None):
    """Palm's quarter car (thesis Eq. 4.2) in sympy.physics.mechanics: positions up from O."""
    x1, x2, u1, u2, y = me.dynamicsymbols("x1 x2 u1 u2 y")
    m1, m2, k1, k2, c, g, L1, L2 = sp.symbols("m1 m2 k1 k2 c g L1 L2")
    N, O = me.ReferenceFrame("N"), me.Point("O")
    O.set_vel(N, 0)
    s = me.System(N, O)
    body = me.Particle("sprung", O.locatenew("P1", x1 * N.z), m1)
    wheel = me.Particle("unsprung", O.locatenew("P2", x2 * N.z), m2)
    road = O.locatenew("R", y * N.z)
    s.q_ind, s.u_ind = [x1, x2], [u1, u2]
    s.kdes = [u1 - x1.diff(T), u2 - x2.diff(T)]
    s.add_bodies(body, wheel)
    body.masscenter.set_vel(N, u1 * N.z)
    wheel.masscenter.set_vel(N, u2 * N.z)
    road.set_vel(N, y.diff(T) * N.z)
    strut = me.LinearPathway(body.masscenter, wheel.masscenter)
    s.add_actuators(me.LinearSpring(k1, strut, L1), me.LinearDamper(c if damping is None else damping, strut),
                    me.LinearSpring(k2, me.LinearPathway(wheel.masscenter, road), L2))
    s.apply_uniform_gravity(-g * N.z)
    return s


def quarter_values():
    ref = Model.load("quarter_car_2dof")
    vals = {k: ref.values[k] for k in ("m1", "m2", "k1", "k2", "c", "g")}
    return ref, dict(vals, L1="0.3 m", L2="0.25 m")


NAMES = {"k1": "spring", "c": "damper", "k2": "tyre"}


def test_quarter_car_equals_the_bundled_one():
    ref, vals = quarter_values()
    m = Model.from_mechanics(quarter_car(), vals, "mech_quarter", coordinates={"x1": "heave", "x2": "wheel"},
                             names=NAMES)
    assert [type(e).__name__ for e in m.topology.elements] == ["Spring", "Damper", "Tyre"]
    assert m.kind("L1") == "length" and m.values["L1"] == pytest.approx(0.3)
    assert [i.name for i in m.topology.inputs] == ["y"] and m.topology.inputs[0].unit == "m"
    a, b = m.linear, ref.linear
    for name in ("M", "C", "K", "B"):
        np.testing.assert_allclose(np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float),
                                   rtol=1e-12, atol=1e-9, err_msg=name)
    mine, theirs = m.modes().modes, ref.modes().modes
    np.testing.assert_allclose([x.omega for x in mine], [x.omega for x in theirs], rtol=1e-10)
    assert [x.label for x in mine] == [x.label for x in theirs] == ["heave", "wheel hop"]
    # the free lengths only move the static position: the tyre still carries the car's weight
    w = (vals["m1"] + vals["m2"]) * vals["g"]
    q0 = np.asarray(a.q0, float)
    np.testing.assert_allclose(vals["k2"] * (0.25 - q0[1]), w, rtol=1e-9)


def _kane_accelerations(system, subs):
    """q'' from sympy.physics.mechanics' own equations (Kane's method)."""
    system.form_eoms()
    mm, f = system.mass_matrix_full.subs(subs), system.forcing_full.subs(subs)
    return np.asarray(mm.LUsolve(f), float).ravel()


def test_equations_equal_sympy_mechanics_own_away_from_equilibrium():
    """Our Lagrange derivation of the converted topology against System.form_eoms (Kane)."""
    ref, vals = quarter_values()
    s = quarter_car()
    m = Model.from_mechanics(s, vals, "mech_quarter", names=NAMES)
    x1, x2, u1, u2, y = me.dynamicsymbols("x1 x2 u1 u2 y")
    state = {x1: 0.55, x2: 0.21, u1: -0.3, u2: 0.8, y: 0.013}
    params = {sp.Symbol(k): float(m.values[k]) for k in m.values}
    kane = _kane_accelerations(s, {**state, **params})
    eom = m.eom
    sym = {str(k): k for k in (*eom.q, *eom.qd, *eom.u, *eom.p)}
    at = {sym["x1"]: 0.55, sym["x2"]: 0.21, sym["x1_dot"]: -0.3, sym["x2_dot"]: 0.8, sym["y"]: 0.013,
          **{sym[k]: float(v) for k, v in m.values.items()}}
    qdd = np.asarray(eom.M.subs(at).LUsolve(eom.F.subs(at)), float).ravel()
    np.testing.assert_allclose(qdd, kane[2:], rtol=1e-12)
    np.testing.assert_allclose(kane[:2], [-0.3, 0.8])


def test_roll_model_with_a_rigid_body_and_a_torque():
    """The thesis's roll model (Eq. 4.4) as a rigid body turned by a torque Mb*h*ay."""
    Z, roll, uz, ur, ay = me.dynamicsymbols("Z roll uz ur ay")
    Mb, Ixx, Iyy, Izz, k, c, L, h, g = sp.symbols("Mb Ixx Iyy Izz k c L h g")
    N, O = me.ReferenceFrame("N"), me.Point("O")
    O.set_vel(N, 0)
    B = N.orientnew("B", "Axis", (roll, N.x))
    G = O.locatenew("G", Z * N.z)
    G.set_vel(N, uz * N.z)
    B.set_ang_vel(N, ur * N.x)
    body = me.RigidBody("body", G, B, Mb, (me.inertia(B, Ixx, Iyy, Izz), G))
    s = me.System(N, O)
    s.q_ind, s.u_ind = [Z, roll], [uz, ur]
    s.kdes = [uz - Z.diff(T), ur - roll.diff(T)]
    s.add_bodies(body)
    for side, yy in (("left", L), ("right", -L)):
        corner = O.locatenew(f"corner_{side}", yy * N.y + (Z + yy * roll) * N.z)   # small angles, as the thesis
        ground = O.locatenew(f"ground_{side}", yy * N.y)
        path = me.LinearPathway(corner, ground)
        s.add_actuators(me.LinearSpring(2 * k, path, 0), me.LinearDamper(2 * c, path))
    s.apply_uniform_gravity(-g * N.z)
    s.add_loads(me.Torque(B, Mb * h * ay * N.x))
    ref = Model.load("roll_2dof", inerters=False)
    vals = {n: ref.values[n] for n in ("Mb", "Ixx", "k", "c", "L", "h", "g")}
    vals.update(Iyy="100 kg*m^2", Izz="120 kg*m^2")
    specs_needed = {"L", "h"}           # appear only inside positions and the torque: no role of their own
    from damper_casadi.params import ParamSpec

    specs = {n: ParamSpec(n, "length", n) for n in specs_needed}
    with pytest.raises(Exception, match="Iyy|Izz"):      # used nowhere in the energy: not parameters
        Model.from_mechanics(s, vals, "mech_roll", coordinates={"Z": "heave", "roll": "roll"}, specs=specs)
    vals.pop("Iyy"), vals.pop("Izz")
    m = Model.from_mechanics(s, vals, "mech_roll", coordinates={"Z": "heave", "roll": "roll"}, specs=specs)
    assert [c.kind for c in m.topology.coordinates] == ["translation", "rotation"]
    assert m.topology.inputs[0].name == "ay" and m.topology.inputs[0].unit == "m/s^2"
    a, b = m.linear, ref.linear
    for name in ("M", "C", "K", "B"):
        np.testing.assert_allclose(np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float),
                                   rtol=1e-12, atol=1e-9, err_msg=name)
    np.testing.assert_allclose([x.omega for x in m.modes().modes], [x.omega for x in ref.modes().modes],
                               rtol=1e-10)


@pytest.mark.needs_cc
def test_a_knee_law_is_fitted_and_exported(tmp_path):
    """A LinearDamper given a knee law: the fit equals the same fit of the bundled knee quarter car."""
    from damper_casadi import FitProblem, FreeParameter, export_c, make_lap, make_roads
    from damper_casadi.symbolic import KneeDamperLaw, symbols

    ref, vals = quarter_values()
    ref = Model.load("quarter_car_2dof", damper="knee")
    vals.pop("c")
    vals.update({k: ref.values[k] for k in ("c1", "c2", "vt")})
    c1, c2, vt = symbols("c1 c2 vt")
    m = Model.from_mechanics(quarter_car(), vals, "mech_knee", names=NAMES, laws={"c": KneeDamperLaw(c1, c2, vt)})
    assert m.kind("c1") == "damping" and m.kind("vt") == "velocity"
    lap = make_lap("default", 0.005, quick=True)
    results = []
    for model, inputs in ((m, {"y": "road.lf"}), (ref, {})):
        roads = make_roads({}, lap, model, inputs)
        prob = FitProblem("mech_fit", model, (FreeParameter("c1", 100, 8000), FreeParameter("c2", 100, 8000)), lap,
                          roads, inputs=inputs, objective_output="tyre.load", transcription="single_shooting",
                          integrator="radau2")
        r = prob.solve()
        assert r.success, r.status
        results.append((prob, r))
    (prob, r), (_, r_ref) = results
    assert r.objective == pytest.approx(r_ref.objective, rel=1e-9)
    for k in ("c1", "c2"):
        assert r.params[k] == pytest.approx(r_ref.params[k], rel=1e-5)
    s = export_c(m, tmp_path / "c", problem=prob, check=True)
    assert all(v["pass"] for v in s["check"].values())
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert {p["name"] for p in manifest["parameter_order"]} >= {"c1", "c2", "vt", "L1", "L2"}


def _particle_system(pos_body, pos_wheel, actuators=None, constraint=False):
    x1, x2, u1, u2, y = me.dynamicsymbols("x1 x2 u1 u2 y")
    m1, m2, k1, c = sp.symbols("m1 m2 k1 c")
    N, O = me.ReferenceFrame("N"), me.Point("O")
    O.set_vel(N, 0)
    s = me.System(N, O)
    P1 = O.locatenew("P1", pos_body(N, x1, x2, y))
    P2 = O.locatenew("P2", pos_wheel(N, x1, x2, y))
    s.q_ind = [x1, x2]
    s.add_bodies(me.Particle("sprung", P1, m1), me.Particle("unsprung", P2, m2))
    R = O.locatenew("R", y * N.z)
    for make in actuators or []:
        s.add_actuators(make(P1, P2, R, k1, c))
    if constraint:
        s.add_holonomic_constraints(x1 - 2 * x2)
    return s


@pytest.mark.parametrize("case, match", [
    ("sideways", "moves sideways"),
    ("damper_to_road", "needs the inputs' rates"),
    ("actuator", "is not supported"),
    ("constraint", "holonomic"),
    ("not_a_system", "expected a sympy.physics.mechanics.System"),
    ("bad_role", "give a role"),
    ("bad_law", "the damping symbol of no LinearDamper"),
])
def test_what_cannot_be_taken_is_refused_naming_it(case, match):
    up = (lambda N, x1, x2, y: x1 * N.z)
    wheel = (lambda N, x1, x2, y: x2 * N.z)
    spring = (lambda P1, P2, R, k1, c: me.LinearSpring(k1, me.LinearPathway(P1, P2)))
    kw = {}
    if case == "sideways":
        s = _particle_system(lambda N, x1, x2, y: x1 * N.z + x2 * N.x, wheel, [spring])
    elif case == "damper_to_road":
        s = _particle_system(up, wheel, [spring, lambda P1, P2, R, k1, c: me.LinearDamper(c, me.LinearPathway(P2, R))])
    elif case == "actuator":
        s = _particle_system(up, wheel, [lambda P1, P2, R, k1, c: me.ForceActuator(k1, me.LinearPathway(P1, P2))])
    elif case == "constraint":
        s = _particle_system(up, wheel, [spring], constraint=True)
    elif case == "not_a_system":
        s = object()
    elif case == "bad_role":
        s, kw = _particle_system(up, wheel, [spring]), {"coordinates": {"x1": "sprung"}}
    else:
        s, kw = _particle_system(up, wheel, [spring]), {"laws": {"d": None}}
    with pytest.raises(TopologyError, match=match):
        Model.from_mechanics(s, {"m1": 1.0, "m2": 1.0, "k1": 1.0, "c": 1.0}, "bad", **kw)


def test_an_inerter_and_lifting_tyres_join_the_mechanics_system():
    """elements= adds what sympy.physics.mechanics has no actuator for (an inerter), and
    liftoff_width= makes the tyres unable to pull: the bundled quarter car with inerters and
    tyre lift-off, matrix for matrix."""
    from damper_casadi.symbolic import Inerter, symbol

    ref = Model.load("quarter_car_2dof", inerters=True, tyre_liftoff=True)
    _, vals = quarter_values()
    vals.update(b=ref.values["b"] or 7.5, liftoff_width=ref.values["liftoff_width"])
    ref_vals = {**ref.values, "b": vals["b"]}
    m = Model.from_mechanics(quarter_car(), vals, "mech_inerter", names=NAMES, liftoff_width=symbol("liftoff_width"),
                             elements=(Inerter("inerter", symbol("x1"), symbol("x2"), symbol("b")),))
    tyre = next(e for e in m.topology.elements if type(e).__name__ == "Tyre")
    assert tyre.liftoff_width == symbol("liftoff_width") and m.kind("b") == "inertance"
    a, b = m.linear, ref.eom.linearise(ref_vals)
    for name in ("M", "C", "K", "B"):
        np.testing.assert_allclose(np.asarray(getattr(a, name), float), np.asarray(getattr(b, name), float),
                                   rtol=1e-10, atol=1e-9, err_msg=name)
    assert np.asarray(a.M, float)[0, 0] == pytest.approx(vals["m1"] + vals["b"])
    with pytest.raises(TopologyError, match="allowed: Spring"):
        Model.from_mechanics(quarter_car(), vals, "bad", names=NAMES, elements=("inerter",))
    with pytest.raises(TopologyError, match="an actuator's already"):
        Model.from_mechanics(quarter_car(), vals, "bad", names=NAMES, liftoff_width=symbol("liftoff_width"),
                             elements=(Inerter("spring", symbol("x1"), symbol("x2"), symbol("b")),))
