"""Shared fixtures: models are derived once per test session (SymPy derivation is the
slow part), and CasADi's JIT files are kept out of the working directory."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest


def _find_shared() -> Path:
    """The project's shared/ folder (beside the checkout, or above it)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "shared" / "data"
        if cand.is_dir():
            return cand
    raise RuntimeError(f"shared/data not found above {here}; the tests read the shared reference data")


SHARED_DATA = _find_shared()


@functools.lru_cache(maxsize=None)
def load_model(name: str, params: str = "unm_fsae_2007", **options):
    from damper_casadi.catalog import Model

    return Model.load(name, params=params, **options)


@pytest.fixture(autouse=True)
def _private_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")
