"""Plain-text tables and setting values as the command line prints them."""

from __future__ import annotations


def aligned(head: list, rows: list) -> list[str]:
    """``head`` and ``rows`` as left-aligned columns two spaces apart, one line each (trailing
    spaces cut)."""
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    return ["  ".join(str(x).ljust(w) for x, w in zip(line, widths)).rstrip() for line in [head, *rows]]


def setting_text(v) -> str:
    """An adjuster's setting: ``3`` for a whole click, ``2.5`` otherwise."""
    return str(int(v)) if float(v).is_integer() else f"{float(v):g}"


def plain_number(x):
    """A whole number as an ``int`` (a click in a file or JSON), any other as a ``float``."""
    return int(x) if float(x).is_integer() else float(x)
