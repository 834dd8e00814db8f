"""A small reader of Magic Formula ``.tir`` tyre property files (MF 5.2 / 6.1 layout).

Only what the grip objective needs is read: the nominal load ``FNOMIN`` and the lateral
peak's load dependence ``PDY1``, ``PDY2`` (friction and its load sensitivity) and
``PVY1``, ``PVY2`` (vertical shift), with the scaling factors ``LFZO``, ``LMUY``, ``LVY``.
The file is ``[SECTION]`` headers and ``KEY = value`` lines; ``$`` and ``!`` start
comments. A coefficient that is required and missing, or any of these that is not a
number, is an error naming the file, the line and the key.
"""

from __future__ import annotations

from pathlib import Path

from damper_casadi.errors import InputDataError

REQUIRED = ("FNOMIN", "PDY1")
OPTIONAL = {"PDY2": 0.0, "PVY1": 0.0, "PVY2": 0.0, "LFZO": 1.0, "LMUY": 1.0, "LVY": 1.0}


def read_tir(path: str | Path) -> dict[str, float]:
    """The coefficients of a ``.tir`` file that the lateral peak needs, as floats."""
    from damper_casadi.textfile import finite_number, read_text

    p = Path(path)
    text = read_text(p, "tyre file", InputDataError, encoding="utf-8-sig")
    found: dict[str, tuple[str, int]] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("$", 1)[0].split("!", 1)[0].strip()
        if not line or line.startswith("["):
            continue
        if "=" not in line:
            continue
        key, _, value = line.partition("=")
        key = key.strip().upper()
        if key in REQUIRED or key in OPTIONAL:
            if key in found:
                raise InputDataError(f"tyre file '{p}': {key} is given twice (lines {found[key][1]} and {n}); "
                                     f"give it once")
            found[key] = (value.strip().strip("'\""), n)
    out: dict[str, float] = {}
    missing = [k for k in REQUIRED if k not in found]
    if missing:
        raise InputDataError(f"tyre file '{p}': missing coefficient(s) {', '.join(missing)} "
                             f"(the lateral peak needs {', '.join(REQUIRED)})")
    for key in (*REQUIRED, *OPTIONAL):
        if key not in found:
            out[key] = OPTIONAL[key]
            continue
        value, n = found[key]
        out[key] = finite_number(value, f"tyre file '{p}' line {n}: {key}", InputDataError)
    if out["FNOMIN"] <= 0:
        raise InputDataError(f"tyre file '{p}': FNOMIN = {out['FNOMIN']:g} must be a positive load [N]")
    for key in ("LFZO", "LMUY"):
        if out[key] <= 0:
            raise InputDataError(f"tyre file '{p}': {key} = {out[key]:g} must be a positive scaling factor")
    if out["PDY1"] * out["LMUY"] <= 0:
        raise InputDataError(f"tyre file '{p}': PDY1 = {out['PDY1']:g} (times LMUY = {out['LMUY']:g}) is the "
                             f"lateral friction coefficient at the nominal load and must be positive")
    return out
