"""2DOF quarter-suspension model (thesis section 4.2.1, Eq. 4.2; Palm's example).

::

        x1 ^   [ m1 ]  sprung mass
               |    |
          k1  [~]  [=] c       (optional inerter b in parallel)
               |    |
        x2 ^   [ m2 ]  unsprung mass
                 |
             k2 [~]            tyre
                 |
        y  ^  ///////          road

Positions are up positive, measured from the unstretched springs, so gravity sags both
masses; ``M = diag(m1, m2)``, ``C = [[c, -c], [-c, c]]``,
``K = [[k1, -k1], [-k1, k1 + k2]]``, ``f = (0, k2 y)`` about equilibrium.
"""

from __future__ import annotations

from damper_casadi.params import ParamSpec
from damper_casadi.symbolic import (
    Body,
    Coordinate,
    Damper,
    Gravity,
    Inerter,
    Input,
    Spring,
    Topology,
    Tyre,
    symbol,
)

from ._common import (
    GRAVITY,
    LIFTOFF,
    check_options,
    damper_law,
    damper_names,
    damper_specs,
)

NAME = "quarter_car_2dof"
DESCRIPTION = "2DOF quarter suspension: sprung and unsprung mass, spring, damper, tyre (Eq. 4.2)"

PARAMETERS = {
    "m1": ParamSpec("m1", "mass", "sprung mass"),
    "m2": ParamSpec("m2", "mass", "unsprung mass"),
    "k1": ParamSpec("k1", "stiffness", "suspension (wheel-rate) stiffness"),
    "k2": ParamSpec("k2", "stiffness", "tyre stiffness"),
    **damper_specs(),
    "b": ParamSpec("b", "inertance", "inerter inertance", "nonnegative"),
    "g": GRAVITY,
    "liftoff_width": LIFTOFF,
}


def required_parameters(damper: str = "linear", inerters: bool = False, tyre_liftoff: bool = False) -> list[str]:
    names = ["m1", "m2", "k1", "k2", *damper_names(damper), "g"]
    if inerters:
        names.append("b")
    if tyre_liftoff:
        names.append("liftoff_width")
    return names


def build(damper: str = "linear", inerters: bool = False, tyre_liftoff: bool = False) -> Topology:
    """Build the quarter car.

    Parameters
    ----------
    damper : {"linear", "knee", "asymmetric_knee", "multi_knee", "spline"}
        Damper law: ``c`` [N*s/m], or the knee ``c1``, ``c2`` [N*s/m], ``vt`` [m/s].
    inerters : bool
        Add an inerter ``b`` [kg] in parallel with spring and damper (not in the thesis).
    tyre_liftoff : bool
        Tyre that cannot pull, smoothed over ``liftoff_width`` [N]; linear tyre otherwise.
    """
    check_options(NAME, damper)
    x1 = Coordinate("x1", role="heave", description="sprung-mass position")
    x2 = Coordinate("x2", role="wheel", description="unsprung-mass position")
    y = Input("y", "m", "road height under the tyre")
    m1, m2, k1, k2, b, g = (symbol(s) for s in ("m1", "m2", "k1", "k2", "b", "g"))
    elements = [
        Spring("spring", x1, x2, k1),
        Damper("damper", x1, x2, damper_law(damper)),
        Tyre("tyre", x2, y.symbol, k2, symbol("liftoff_width") if tyre_liftoff else None),
    ]
    if inerters:
        elements.insert(2, Inerter("inerter", x1, x2, b))
    return Topology(
        name=NAME,
        coordinates=(x1, x2),
        bodies=(Body("sprung", m1, x1), Body("unsprung", m2, x2)),
        elements=tuple(elements),
        inputs=(y,),
        gravity=Gravity(g),
        description=DESCRIPTION,
    )
