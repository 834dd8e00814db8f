"""Quarter car with a strut network between body and wheel (Smith and Wang 2004's car).

::

        zs ^   [ ms ]  sprung mass
               |    |
           k  [~]  [strut]    static spring in parallel with the strut network
               |    |         (e.g. "c", "b|c", "(b|c)-k1": see damper_casadi.symbolic.networks)
        zu ^   [ mu ]  unsprung mass
                 |
            kt  [~]           tyre (undamped)
                 |
        y  ^  ///////          road

The strut's internal nodes are coordinates ``node1, node2, ...`` each with the node mass
``m_node`` [kg]. Parameters: ``ms, mu, k, kt, g``; the strut's dampers (the damper law's
names: ``c`` for the linear law), inerters ``b``, springs ``k1, k2, ...``, ``m_node``.
"""

from __future__ import annotations

from damper_casadi.params import ParamSpec
from damper_casadi.symbolic import (
    Body,
    Coordinate,
    Gravity,
    Input,
    Output,
    Spring,
    Topology,
    Tyre,
    accel_symbol,
    symbol,
)

from ._common import (
    GRAVITY,
    LIFTOFF,
    check_options,
    damper_law,
    damper_specs,
    strut,
    strut_parameter_names,
)

NAME = "quarter_car_strut"
DESCRIPTION = "quarter car (Smith & Wang 2004): sprung and unsprung mass, static spring, a strut network, tyre"

PARAMETERS = {
    "ms": ParamSpec("ms", "mass", "sprung mass"),
    "mu": ParamSpec("mu", "mass", "unsprung mass"),
    "k": ParamSpec("k", "stiffness", "static spring (in parallel with the strut)"),
    "kt": ParamSpec("kt", "stiffness", "tyre stiffness"),
    **damper_specs(),
    "b": ParamSpec("b", "inertance", "strut inerter", "nonnegative"),
    "b_2": ParamSpec("b_2", "inertance", "strut inerter 2", "nonnegative"),
    "k1": ParamSpec("k1", "stiffness", "strut spring 1"),
    "k2": ParamSpec("k2", "stiffness", "strut spring 2"),
    "k3": ParamSpec("k3", "stiffness", "strut spring 3"),
    "m_node": ParamSpec("m_node", "mass", "mass of each strut node (the moving parts between two elements; 0: ideal)",
                        "nonnegative"),
    "g": GRAVITY,
    "liftoff_width": LIFTOFF,
}


def required_parameters(damper: str = "linear", strut: str = "c", tyre_liftoff: bool = False) -> list[str]:
    net = _strut(strut)
    names = ["ms", "mu", "k", "kt", *strut_parameter_names(net, damper, ""), "g"]
    if tyre_liftoff:
        names.append("liftoff_width")
    return names


def _strut(text):
    net = strut(text, f"model '{NAME}': option strut")
    if net is None:
        raise ValueError(f"model '{NAME}': option strut is empty; e.g. 'c', 'b|c', '(b|c)-k1'")
    return net


def build(damper: str = "linear", strut: str = "c", tyre_liftoff: bool = False) -> Topology:
    """Build the quarter car.

    Parameters
    ----------
    damper : {"linear", "knee", "asymmetric_knee", "multi_knee", "spline"}
        The law of every damper of the strut.
    strut : str
        The strut network (``"c"``: a damper, the conventional strut).
    tyre_liftoff : bool
        A tyre that cannot pull, smoothed over ``liftoff_width`` [N].
    """
    check_options(NAME, damper)
    net = _strut(strut)
    zs = Coordinate("zs", role="heave", description="sprung-mass position")
    zu = Coordinate("zu", role="wheel", description="unsprung-mass position")
    y = Input("y", "m", "road height under the tyre")
    ms, mu, k, kt, g = (symbol(s) for s in ("ms", "mu", "k", "kt", "g"))
    parts = net.parts(zs, zu, law=lambda s: damper_law(damper, s), suffix="", tag="", where="strut")
    tyre = Tyre("tyre", zu, y.symbol, kt, symbol("liftoff_width") if tyre_liftoff else None)
    return Topology(
        name=NAME,
        coordinates=(zs, *parts.coordinates, zu),
        bodies=(Body("sprung", ms, zs), *parts.bodies, Body("unsprung", mu, zu)),
        elements=(Spring("spring", zs, zu, k), *parts.elements, tyre),
        inputs=(y,),
        gravity=Gravity(g),
        outputs=(Output("body_acc", accel_symbol(zs), "m/s^2", "sprung-mass acceleration"),),
        description=f"{DESCRIPTION}; strut {net.text}",
    )
