"""A CSV table with units in its header (``name [unit]``), ``#`` comment lines, and one clear
error per bad cell: the reader under dyno files and damper logs."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from damper_casadi.errors import InputDataError


def name_and_unit(field: str) -> tuple[str, str]:
    """A header field ``velocity [in/s]`` as ``("velocity", "in/s")`` (no brackets: no unit, "")."""
    h = field.strip()
    if h.endswith("]") and "[" in h:
        name, unit = h[:-1].split("[", 1)
        return name.strip(), unit.strip()
    return h, ""


def header(fields: list[str], where: str) -> dict:
    """Column name (lower case) -> (index, unit as written)."""
    out = {}
    for j, h in enumerate(fields):
        name, unit = name_and_unit(h)
        if not name:
            raise InputDataError(f"{where}: column {j + 1} has no name in the header")
        if name.lower() in out:
            raise InputDataError(f"{where}: column '{name}' appears twice in the header")
        out[name.lower()] = (j, unit)
    return out


def rows(path: Path, what: str = "file") -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header's fields and every data row with its line number (``#`` lines skipped)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise InputDataError(f"{what} '{path}': cannot be read ({e})") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputDataError(f"{what} '{path}': no header and no data (only comments or empty)")
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in lines)))
    parsed = list(reader)
    return parsed[0], [(lines[k][0], r) for k, r in enumerate(parsed[1:], 1)]


def column(rows, j: int, name: str, where: str) -> np.ndarray:
    out = np.empty(len(rows))
    for k, (line, r) in enumerate(rows):
        text = r[j].strip() if j < len(r) else ""
        try:
            x = float(text)
        except ValueError:
            x = math.nan
        if not math.isfinite(x):
            raise InputDataError(f"{where}: line {line}: {name} = {text!r} is not a finite number; every point needs "
                                 f"a finite {name}")
        out[k] = x
    return out
