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


@pytest.fixture(autouse=True, scope="session")
def _private_build_cache(tmp_path_factory):
    """Compiled libraries go to a per-session cache, not the user's."""
    old = os.environ.get("DAMPER_CASADI_CACHE")
    os.environ["DAMPER_CASADI_CACHE"] = str(tmp_path_factory.mktemp("build_cache"))
    yield
    if old is None:
        os.environ.pop("DAMPER_CASADI_CACHE", None)
    else:
        os.environ["DAMPER_CASADI_CACHE"] = old
