"""Pieces shared by the bundled model factories."""

from __future__ import annotations

from damper_casadi.errors import DamperCasadiError
from damper_casadi.params import ParamSpec
from damper_casadi.symbolic import KneeDamperLaw, LinearDamperLaw, symbol

DAMPER_LAWS = ("linear", "knee")


def check_options(model: str, damper: str, tyre_liftoff: bool | None = None) -> None:
    if damper not in DAMPER_LAWS:
        raise DamperCasadiError(
            f"model '{model}': damper={damper!r} is not a damper law; allowed: {', '.join(DAMPER_LAWS)}"
        )


def damper_specs(suffix: str = "", where: str = "") -> dict[str, ParamSpec]:
    """Specs of the linear (c) and knee (c1, c2, vt) damper parameters."""
    w = f" ({where})" if where else ""
    return {
        f"c{suffix}": ParamSpec(f"c{suffix}", "damping", f"linear damping{w}", "nonnegative"),
        f"c1{suffix}": ParamSpec(f"c1{suffix}", "damping", f"knee damper low-speed slope{w}", "nonnegative"),
        f"c2{suffix}": ParamSpec(f"c2{suffix}", "damping", f"knee damper high-speed slope{w}", "nonnegative"),
        f"vt{suffix}": ParamSpec(f"vt{suffix}", "velocity", f"knee damper knee velocity{w}", "positive"),
    }


def damper_names(damper: str, suffix: str = "") -> list[str]:
    return [f"c{suffix}"] if damper == "linear" else [f"c1{suffix}", f"c2{suffix}", f"vt{suffix}"]


def damper_law(damper: str, suffix: str = "", scale=1):
    """The law with parameter symbols; ``scale`` multiplies the force (merged corners)."""
    if damper == "linear":
        return LinearDamperLaw(scale * symbol(f"c{suffix}"))
    return KneeDamperLaw(
        scale * symbol(f"c1{suffix}"), scale * symbol(f"c2{suffix}"), symbol(f"vt{suffix}")
    )


GRAVITY = ParamSpec("g", "acceleration", "gravitational acceleration")
CG_HEIGHT = ParamSpec("h", "length", "centre-of-gravity height above ground (roll/pitch moment arm)")
LIFTOFF = ParamSpec(
    "liftoff_width", "force", "tyre lift-off smoothing width (load below which the tyre unloads smoothly)"
)


def rate(expr, coordinates):
    """Time derivative of a position expression of the coordinates (no input dependence)."""
    import sympy as sp

    from damper_casadi.symbolic import rate_symbol

    return sp.Add(*[sp.diff(expr, c.symbol) * rate_symbol(c) for c in coordinates])


def accel(expr, coordinates):
    """Second time derivative of a position expression of the coordinates."""
    import sympy as sp

    from damper_casadi.symbolic import accel_symbol, rate_symbol

    v = rate(expr, coordinates)
    return sp.Add(
        *[sp.diff(v, c.symbol) * rate_symbol(c) for c in coordinates],
        *[sp.diff(expr, c.symbol) * accel_symbol(c) for c in coordinates],
    )
