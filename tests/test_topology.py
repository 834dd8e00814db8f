"""Elements, damper laws and topology validation."""

import numpy as np
import pytest
import sympy as sp

from damper_casadi import TopologyError
from damper_casadi.symbolic import (
    Body,
    Coordinate,
    Damper,
    Inerter,
    KneeDamperLaw,
    LinearDamperLaw,
    Spring,
    Topology,
    Tyre,
    body_point,
    derive,
    symbol,
    symbols,
)


def test_knee_law_slopes_and_symmetry():
    c1, c2, vt, v = 3000.0, 800.0, 0.05, symbol("v")
    law = KneeDamperLaw(c1, c2, vt)
    f = sp.lambdify(v, law.force(v))
    df = sp.lambdify(v, sp.diff(law.force(v), v))
    assert df(0.0) == pytest.approx(c1, rel=1e-12)
    assert df(50 * vt) == pytest.approx(c2, rel=1e-12)
    # far above the knee: F = c2 v + (c1 - c2) vt (the bilinear curve's asymptote)
    assert f(1.0) == pytest.approx(c2 * 1.0 + (c1 - c2) * vt, rel=1e-12)
    assert f(-0.3) == pytest.approx(-f(0.3), rel=1e-14)
    assert LinearDamperLaw(c1).force(v) == c1 * v


def test_tyre_liftoff_is_smooth_nonnegative_and_near_linear():
    z, road = symbols("z road")
    kt, w = 96_000.0, 20.0
    t = Tyre("t", z, road, kt, liftoff_width=w)
    load = sp.lambdify((z, road), t.load())
    lin = sp.lambdify((z, road), Tyre("t", z, road, kt).load())
    zs = np.linspace(-0.02, 0.02, 401)
    vals = load(zs, 0.0)
    assert np.all(vals > 0)
    # within w/2 of the linear load in compression, and -> 0 when lifted off
    assert np.max(np.abs(vals - np.maximum(lin(zs, 0.0), 0))) <= w / 2 + 1e-9
    assert load(0.02, 0.0) == pytest.approx(w**2 / (4 * kt * 0.02), rel=1e-3)  # ~0.05 N
    # derivative continuous across lift-off
    d = sp.lambdify((z, road), sp.diff(t.load(), z))
    assert d(0.0, 0.0) == pytest.approx(-kt / 2)


def test_body_point_small_and_exact_angles():
    Z, phi, th, x, y = symbols("Z phi theta x y")
    p = body_point("c", Z, roll=phi, pitch=th, x=x, y=y)
    assert sp.expand(p.z - (Z + y * phi - x * th)) == 0
    pe = body_point("c", Z, roll=phi, pitch=th, x=x, y=y, exact=True)
    assert sp.expand(pe.z - (Z + y * sp.sin(phi) - x * sp.sin(th))) == 0


def test_massless_node_is_named_not_a_singular_matrix():
    m, k1, k2 = symbols("m k1 k2")
    x1, node = Coordinate("x1"), Coordinate("node")
    top = Topology(
        "massless",
        coordinates=(x1, node),
        bodies=(Body("mass", m, x1),),
        elements=(Spring("s1", x1, node, k1), Spring("s2", node, 0, k2)),
    )
    with pytest.raises(TopologyError, match="coordinate 'node' has neither mass nor inertance"):
        derive(top)


def test_inertance_alone_is_enough_mass():
    m, k1, k2, b = symbols("m k1 k2 b")
    x1, node = Coordinate("x1"), Coordinate("node")
    top = Topology(
        "inerter_node",
        coordinates=(x1, node),
        bodies=(Body("mass", m, x1),),
        elements=(Spring("s1", x1, node, k1), Inerter("b1", node, 0, b), Spring("s2", node, 0, k2)),
    )
    eom = derive(top)
    assert eom.M[1, 1] == b


def test_validation_collects_every_problem():
    m, k, c = symbols("m k c")
    x, y = Coordinate("x"), Coordinate("y", role="spinning")  # bad role, and massless
    ghost = symbol("ghost")
    top = Topology(
        "broken",
        coordinates=(x, y),
        inputs=("road",),
        bodies=(Body("mass", m, x), Body("mass", m, x)),
        elements=(
            Spring("s", x, 0, k),
            Spring("s", x, 0, k),
            Spring("floating", 0, 0, k),
            Damper("d_to_road", x, symbol("road"), LinearDamperLaw(c)),
            Tyre("t", x, ghost, k),
        ),
    )
    with pytest.raises(TopologyError) as err:
        top.validate()
    msg = str(err.value)
    assert "body/element name 'mass' is used 2 times" in msg
    assert "body/element name 's' is used 2 times" in msg
    assert "spring 'floating' is dangling" in msg
    assert "damper 'd_to_road' has an end that moves with an input" in msg
    assert "tyre 't' road 'ghost' is not a declared input" in msg
    assert "coordinate 'y' has neither mass nor inertance" in msg
    assert "coordinate 'y' has role 'spinning'" in msg
    assert len(err.value.problems) >= 6


def test_declared_parameters_catch_typos():
    m, k = symbols("m k")
    x = Coordinate("x")
    top = Topology(
        "typo",
        coordinates=(x,),
        bodies=(Body("mass", m, x),),
        elements=(Spring("s", x, 0, symbol("kk")),),
        parameters=(m, k),
    )
    with pytest.raises(TopologyError, match="spring 's' uses 'kk'"):
        top.validate()


def test_duplicate_output_names_are_rejected():
    from damper_casadi.symbolic import Output

    m, k = symbols("m k")
    x = Coordinate("x")
    top = Topology(
        "dup",
        coordinates=(x,),
        bodies=(Body("mass", m, x),),
        elements=(Spring("s", x, 0, k),),
        outputs=(Output("s.force", x),),
    )
    with pytest.raises(TopologyError, match="output name 's.force'"):
        derive(top)


def test_a_string_element_and_a_self_joined_spring_are_topology_errors():
    from damper_casadi.errors import TopologyError
    from damper_casadi.symbolic import Body, Coordinate, Damper, LinearDamperLaw, Spring, Topology, symbols

    m, k, c = symbols("m k c")
    z = Coordinate("z")
    with pytest.raises(TopologyError, match="'spring' in elements is not a Spring"):
        Topology("t", (z,), bodies=(Body("b", m, z),), elements=("spring",)).validate()
    with pytest.raises(TopologyError, match="spring 's' joins a point to itself"):
        Topology("t", (z,), bodies=(Body("b", m, z),), elements=(Spring("s", z, z, k),)).validate()
    with pytest.raises(TopologyError, match="damper 'd' joins a point to itself"):
        Topology("t", (z,), bodies=(Body("b", m, z),),
                 elements=(Spring("s", z, 0, k), Damper("d", 2 * z.symbol, z.symbol + z.symbol, LinearDamperLaw(c)))).validate()
