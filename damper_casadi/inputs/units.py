"""Channel units for laps and logs: pint conversion to SI with telemetry spellings.

Loggers write ``G`` or ``g`` for standard gravity (pint's ``g`` is the gram), ``km/h``,
``kph``, ``mph``, ``deg/s``; this module maps those spellings before asking pint.
"""

from __future__ import annotations

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.params import unit_registry

#: channel kinds: pint dimensionality and the SI unit values are converted to
CHANNEL_KINDS = {
    "time": ("[time]", "s"),
    "acceleration": ("[length]/[time]**2", "m/s**2"),
    "speed": ("[length]/[time]", "m/s"),
    "distance": ("[length]", "m"),
    "curvature": ("1/[length]", "1/m"),
    "angular_rate": ("1/[time]", "rad/s"),
    "length": ("[length]", "m"),
    "force": ("[force]", "N"),
}

_ALIASES = {
    "g": "g_0",
    "G": "g_0",
    "gee": "g_0",
    "kph": "km/h",
    "kmh": "km/h",
    "km/hr": "km/h",
    "m/s2": "m/s**2",
    "m/s^2": "m/s**2",
    "ft/s2": "ft/s**2",
    "ft/s^2": "ft/s**2",
    "deg/s": "deg/s",
    "1/m": "1/m",
    "": "",
}


def normalise_unit(unit: str, kind: str) -> str:
    u = unit.strip()
    if kind == "acceleration" and u in ("g", "G", "gee"):
        return "g_0"
    return _ALIASES.get(u, u)


def to_si(values, unit: str, kind: str, where: str) -> np.ndarray:
    """Convert ``values`` given in ``unit`` to the SI unit of ``kind``.

    Raises
    ------
    InputDataError
        Naming ``where`` (file and column) when the unit is unknown or of the wrong kind.
    """
    import pint

    dim, si = CHANNEL_KINDS[kind]
    ureg = unit_registry()
    u = normalise_unit(unit, kind)
    try:
        q = ureg.Quantity(1.0, u) if u else ureg.Quantity(1.0)
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError, AttributeError, TypeError, ValueError) as e:
        raise InputDataError(f"{where}: unknown unit '{unit}' ({e}); expected a unit of {kind}, e.g. {_example(kind)}") from None
    if not q.check(dim):
        raise InputDataError(
            f"{where}: unit '{unit}' is not a unit of {kind} ({dim}); e.g. {_example(kind)}"
        )
    factor = float(q.to(si).magnitude)
    return np.asarray(values, dtype=float) * factor


def _example(kind: str) -> str:
    return {
        "time": "'s' or 'ms'",
        "acceleration": "'m/s^2', 'g' or 'ft/s^2'",
        "speed": "'m/s', 'km/h' or 'mph'",
        "distance": "'m', 'km' or 'mi'",
        "curvature": "'1/m'",
        "force": "'N', 'kN' or 'lbf'",
        "angular_rate": "'rad/s' or 'deg/s'",
        "length": "'m' or 'in'",
    }[kind]
