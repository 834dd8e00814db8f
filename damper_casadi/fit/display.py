"""How a fit's parameters are shown: SI, or the thesis's US customary units (damping in
lbf*s/in, velocities in in/s), and which of the two a result is shown in unless asked."""

from __future__ import annotations

from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.roads import INCH

LBF_S_PER_IN = 4.4482216152605 / INCH  # N*s/m in one lbf*s/in

UNIT_SYSTEMS = ("si", "us")


def display_value(kind: str, v: float, units: str = "us") -> tuple[float, str]:
    """A value [SI] of a parameter of quantity ``kind`` for display: ``units="us"`` the
    thesis's units (damping in lbf*s/in, velocities in in/s, others in their SI unit),
    ``"si"`` its SI unit."""
    from damper_casadi.params import KINDS

    if units not in UNIT_SYSTEMS:
        raise DamperCasadiError(f"units {units!r}; allowed: {', '.join(UNIT_SYSTEMS)}")
    if units == "us":
        if kind == "damping":
            return v / LBF_S_PER_IN, "lbf*s/in"
        if kind == "velocity":
            return v / INCH, "in/s"
    return v, KINDS.get(kind, ("", "SI", ""))[1]


def default_units(result) -> str:
    """The unit system a result (a FitResult, or a row of ``run`` with its ``convention``) is
    shown in unless asked: SI, but the thesis's raw parameter set (its Tables 5.1-5.5) keeps
    US customary."""
    conv = result.get("convention") if isinstance(result, dict) else result.provenance.get("convention")
    return "us" if conv == "raw" else "si"
