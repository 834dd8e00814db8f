"""Shared fixtures: models are derived once per test session (SymPy derivation is the
slow part), and CasADi's JIT files are kept out of the working directory."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest

# one BLAS thread in each test process (where the caller has not chosen): the suite runs in two
# xdist workers on two cores, and two BLAS pools of a thread per core spin against each other on
# the small matrices of the screens and fits (a numpy-heavy fifth of the suite ran 13 % faster);
# set before the tests import NumPy, inherited by the processes they start
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_collection_modifyitems(config, items):
    """``needs_cc`` tests are skipped, saying so, where no C compiler is found (CI has one and
    runs them all); the markers themselves are registered in pyproject.toml (strict)."""
    if not any(item.get_closest_marker("needs_cc") for item in items):
        return
    from damper_casadi.compiled.build import have_compiler

    if have_compiler():
        return
    skip = pytest.mark.skip(reason="needs a C compiler (none found: set CC or install cc)")
    for item in items:
        if item.get_closest_marker("needs_cc"):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def opentrack_log(tmp_path_factory):
    """A generated OpenTRACK export (see fixtures_data.write_opentrack_log)."""
    from fixtures_data import write_opentrack_log

    return write_opentrack_log(tmp_path_factory.mktemp("logs") / "Synthetic_Data.csv")


@pytest.fixture(scope="session")
def circuit_csv(tmp_path_factory):
    """A generated circuit in the TUMFTM CSV format, at three sizes."""
    from fixtures_data import write_tumftm_csv

    d = tmp_path_factory.mktemp("tracks")
    return [write_tumftm_csv(d / f"circuit_{s}.csv", scale=s) for s in (0.6, 1.0, 1.6)]


@functools.lru_cache(maxsize=None)
def load_model(name: str, params: str = "unm_fsae_2007", **options):
    from damper_casadi.catalog import Model

    return Model.load(name, params=params, **options)


#: the bundled set's implausible pitch inertia warns whenever it is loaded (tests/test_plausibility.py
#: checks that it does); elsewhere that warning line would be an extra line beside the one-line errors
#: the tests check, appearing or not depending on which test first loaded the set. Off in the tests
#: and their subprocesses; test_plausibility.py turns it back on where it looks for it.
os.environ["DAMPER_CASADI_PLAUSIBILITY"] = "off"

#: The suite's libraries compile at -O0 (damper_casadi.compiled.build.OPTIMIZE_ENV): its quick laps
#: spend more in the compiler than in the libraries (full7_asym_knee's perturbed starts from an empty
#: cache: 39 s at -O2, 11 s at -O0, the same iterations); the same generated code, so the same
#: arithmetic. CI's wheel smoke test runs the main job at the default -O2. Set it to 2 to test that.
os.environ.setdefault("DAMPER_CASADI_OPTIMIZE", "0")


@pytest.fixture(autouse=True)
def _no_plausibility_warnings():
    import warnings

    from damper_casadi.plausibility import PlausibilityWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlausibilityWarning)
        yield


@pytest.fixture(autouse=True)
def _private_cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True, scope="session")
def _private_build_cache(tmp_path_factory):
    """Compiled libraries go to a cache of this test run, not the user's: one for all of the
    run's xdist workers (the folder above each worker's own), so a library two workers need is
    compiled once (the build cache's lock makes the second wait for the first's build)."""
    old = os.environ.get("DAMPER_CASADI_CACHE")
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # pytest-of-USER/pytest-N: the run's, shared by its workers
    (base / "build_cache").mkdir(exist_ok=True)
    os.environ["DAMPER_CASADI_CACHE"] = str(base / "build_cache")
    yield
    if old is None:
        os.environ.pop("DAMPER_CASADI_CACHE", None)
    else:
        os.environ["DAMPER_CASADI_CACHE"] = old


def thesis_settings_problem(name: str, folder: Path) -> Path:
    """A copy of bundled problem ``name`` with the thesis's numerics -- RK4, the start at rest,
    corner damping bounded at 3000 N*s/m -- for tests of machinery (multi-start, sweeps) whose
    expected behaviour was established with them."""
    from damper_casadi.fit.problem_file import problem_path

    text = problem_path(name).read_text()
    text = text.replace('integrator = "radau2"', 'integrator = "rk4"\ninitial_state = "rest"')
    text = text.replace('upper = "12000 N*s/m"', 'upper = "3000 N*s/m"')
    out = Path(folder) / f"{name}_thesis.toml"
    out.write_text(text)
    return out


def assert_screen_gradient(sc, v: dict, J: float, g) -> None:
    """A topology-search screen's exact gradient ``g`` of ``J`` at ``v`` is the central
    difference of its value, each free parameter stepped by 1e-5 of itself."""
    import pytest

    for i, n in enumerate(sc.free):
        h = v[n] * 1e-5
        hi, lo = dict(v), dict(v)
        hi[n] += h
        lo[n] -= h
        fd = (sc.evaluate(hi, False)[0] - sc.evaluate(lo, False)[0]) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-9 * J / v[n])


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory):
    """The README's first command, ``damper-casadi run --quick --json --out results``, run once in a
    process of its own for the whole test run: the first xdist worker to ask runs it under a lock,
    the other reads what it left (the README test checks its outputs, the Ctrl-C test compares a
    resumed run with it). Returns (exit code, stdout, stderr, the folder holding ``results/``)."""
    import json
    import subprocess
    import sys

    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    folder = base / "quick_run"
    done = base / "quick_run.json"
    with open(base / "quick_run.lock", "a+") as fh:
        try:
            import fcntl

            fcntl.flock(fh, fcntl.LOCK_EX)
        except ImportError:  # pragma: no cover - not POSIX: each worker runs its own (in its own folder)
            folder, done = tmp_path_factory.mktemp("quick_run"), tmp_path_factory.getbasetemp() / "quick_run.json"
        if not done.exists():
            folder.mkdir(exist_ok=True)
            r = subprocess.run([sys.executable, "-m", "damper_casadi", "run", "--quick", "--json", "--out", "results"],
                               cwd=folder, capture_output=True, text=True, timeout=1800)
            done.write_text(json.dumps({"rc": r.returncode, "stdout": r.stdout, "stderr": r.stderr}))
        out = json.loads(done.read_text())
    return out["rc"], out["stdout"], out["stderr"], folder
