"""2DOF half-car roll model (thesis section 4.2.2, Eq. 4.4).

All of the car's mass is sprung. Each side carries two corners (front and rear merged)
of spring ``k`` (wheel rate and tyre in series), damper ``c`` and inerter ``b`` to fixed
ground at ``y = +L`` (left) and ``y = -L`` (right)::

          left (y = +L)          right (y = -L)
        +-------------[ Mb, Ixx ]-------------+      Z up, roll lifts the left side
        |                   |                 |
   2k [~] [=] 2c [I] 2b     T(t)         2k [~] [=] 2c [I] 2b
        |                                     |
     ///////                               ///////

``M = diag(Mb + 4b, Ixx + 4bL^2)``, ``C = diag(4c, 4cL^2)``, ``K = diag(4k, 4kL^2)`` and
the roll moment is ``T = Mb*h*ay`` (lateral acceleration ``ay`` to the left, a left turn,
rolls the body right side down: the outside side carries the load).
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
    Moment,
    Output,
    Spring,
    Topology,
    body_point,
    symbol,
)

from ._common import (
    CG_HEIGHT,
    GRAVITY,
    accel,
    check_options,
    damper_law,
    damper_names,
    damper_specs,
    rate,
)

NAME = "roll_2dof"
DESCRIPTION = "2DOF half-car roll: heave and roll of one mass on side springs and dampers (Eq. 4.4)"

PARAMETERS = {
    "Mb": ParamSpec("Mb", "mass", "body mass (the whole car)"),
    "Ixx": ParamSpec("Ixx", "inertia", "roll moment of inertia"),
    "k": ParamSpec("k", "stiffness", "equivalent corner stiffness (wheel rate and tyre in series)"),
    **damper_specs(),
    "b": ParamSpec("b", "inertance", "corner inerter inertance", "nonnegative"),
    "L": ParamSpec("L", "length", "half track (lateral distance of each side from the CG)"),
    "h": CG_HEIGHT,
    "g": GRAVITY,
}


def required_parameters(damper: str = "linear", inerters: bool = True) -> list[str]:
    names = ["Mb", "Ixx", "k", *damper_names(damper), "L", "h", "g"]
    if inerters:
        names.append("b")
    return names


def build(damper: str = "linear", inerters: bool = True, exact_angles: bool = False) -> Topology:
    """Build the roll model.

    Parameters
    ----------
    damper : {"linear", "knee", "asymmetric_knee", "multi_knee", "spline"}
    inerters : bool
        Inerters ``b`` [kg] at each corner (zero inertance reproduces the thesis).
    exact_angles : bool
        Corner heights with ``sin(roll)`` instead of the small-angle ``roll``.
    """
    check_options(NAME, damper)
    Z = Coordinate("Z", role="heave", description="body heave")
    roll = Coordinate("roll", kind="rotation", role="roll", description="body roll (left side up)")
    ay = Input("ay", "m/s^2", "lateral acceleration (to the left)")
    Mb, Ixx, k, b, L, h, g = (symbol(s) for s in ("Mb", "Ixx", "k", "b", "L", "h", "g"))
    elements = []
    outputs = []
    for side, y in (("left", L), ("right", -L)):
        corner = body_point(f"corner_{side}", Z, roll=roll, y=y, exact=exact_angles)
        law = damper_law(damper, scale=2)
        elements.append(Spring(f"spring_{side}", corner, 0, 2 * k))
        elements.append(Damper(f"damper_{side}", corner, 0, law))
        # load on the ground under this side: the suspension's compression force
        load = -(2 * k * corner.z + law.force(rate(corner.z, (Z, roll))))
        if inerters:
            elements.append(Inerter(f"inerter_{side}", corner, 0, 2 * b))
            load = load - 2 * b * accel(corner.z, (Z, roll))
        outputs.append(Output(f"F_{side}", load, "N", f"ground load under the {side} side"))
    elements.append(Moment("roll_moment", roll, Mb * h * ay.symbol))
    outputs.append(
        Output("dW", outputs[1].expr - outputs[0].expr, "N", "lateral load transfer F_right - F_left")
    )
    return Topology(
        name=NAME,
        coordinates=(Z, roll),
        bodies=(Body("body", Mb, Z, rotations=((roll, Ixx),)),),
        elements=tuple(elements),
        inputs=(ay,),
        gravity=Gravity(g),
        outputs=tuple(outputs),
        description=DESCRIPTION,
    )

