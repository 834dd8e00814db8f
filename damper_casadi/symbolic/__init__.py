"""Symbolic layer (SymPy only, never CasADi): elements, topologies, Lagrange, linearisation.

Example: a quarter car in a few lines::

    from damper_casadi.symbolic import *  # noqa  (or import the names you need)
    m1, m2, k1, k2, c, g = symbols("m1 m2 k1 k2 c g")
    zs = Coordinate("zs", role="heave"); zu = Coordinate("zu", role="wheel")
    top = Topology("quarter", coordinates=(zs, zu), inputs=("road",),
                   bodies=(Body("sprung", m1, zs), Body("unsprung", m2, zu)),
                   elements=(Spring("spring", zs, zu, k1),
                             Damper("damper", zs, zu, LinearDamperLaw(c)),
                             Tyre("tyre", zu, symbol("road"), k2)),
                   gravity=Gravity(g))
    eom = derive(top)
"""

from damper_casadi.symbolic.elements import (
    AsymmetricKneeLaw,
    Body,
    BumpStop,
    Coordinate,
    Damper,
    DamperLaw,
    Force,
    Gravity,
    Inerter,
    KneeDamperLaw,
    LinearDamperLaw,
    Moment,
    MultiKneeLaw,
    Output,
    Point,
    SplineDamperLaw,
    Spring,
    Tyre,
    as_expr,
    body_point,
    check_damper_law,
    register_damper_law,
    symbol,
    symbols,
)
from damper_casadi.symbolic.lagrange import EquationsOfMotion, LinearModel, derive
from damper_casadi.symbolic.mechanics import MechanicsError, topology_from_mechanics
from damper_casadi.symbolic.topology import Input, Topology, accel_symbol, rate_symbol

__all__ = [
    "BumpStop",
    "AsymmetricKneeLaw",
    "Body",
    "Coordinate",
    "Damper",
    "DamperLaw",
    "EquationsOfMotion",
    "Force",
    "Gravity",
    "Inerter",
    "Input",
    "KneeDamperLaw",
    "LinearDamperLaw",
    "LinearModel",
    "MechanicsError",
    "Moment",
    "MultiKneeLaw",
    "Output",
    "Point",
    "SplineDamperLaw",
    "Spring",
    "Topology",
    "Tyre",
    "accel_symbol",
    "as_expr",
    "body_point",
    "derive",
    "rate_symbol",
    "symbol",
    "symbols",
    "topology_from_mechanics",
    "check_damper_law",
    "register_damper_law",
]
