"""Old import paths that keep working for one version (0.2) after the restructuring of 0.2.

A module that moved leaves a two-line file at its old path calling :func:`moved`: importing the
old path warns (``DeprecationWarning``, naming the new path) and gives the new module itself (the
same object, so ``isinstance`` checks and monkeypatches see one module)."""

from __future__ import annotations

import importlib
import sys
import warnings


def moved(old: str, new: str) -> None:
    """Make ``old`` (a module being imported) an alias of module ``new``, with a warning."""
    warnings.warn(f"{old} moved to {new}; import it from there (the old path goes after version 0.2)",
                  DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
