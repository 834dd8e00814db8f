"""Bad input and hostile outputs (#15): sizes refused before memory is spent, compilers and
caches that misbehave, obstacles in output folders, interrupted runs, full devices."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from damper_casadi.cli import main


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("damper-casadi: error:")]
    assert len(lines) == 1, err
    return lines[0]


# --- sizes ---------------------------------------------------------------------------------------

def test_a_lap_too_large_for_memory_is_refused_with_its_size_before_anything_is_built(capsys, tmp_path):
    rc, out, err = _cli(capsys, "lap", "from-track", "FSG", "--laps", "100000", "--out", tmp_path / "x.csv")
    msg = _one_line(err)
    assert rc == 2 and "samples" in msg and "100000 laps" in msg and "GB" in msg
    assert not (tmp_path / "x.csv").exists()


def test_resampling_to_a_tiny_step_is_refused_with_the_number(tmp_path):
    from damper_casadi import DamperCasadiError
    from damper_casadi.inputs import Lap

    f = tmp_path / "lap.csv"
    f.write_text("time [s],ay [m/s^2],ax [m/s^2],az [m/s^2],speed [m/s]\n0,1,0,0,20\n80,1,0,0,20\n")
    with pytest.raises(DamperCasadiError, match=r"800,000,001 samples"):
        Lap.from_csv(f).resample(1e-7)


def test_a_quick_fit_on_a_huge_lap_file_resamples_only_its_head(tmp_path):
    from damper_casadi.fit.problem_file import make_lap

    f = tmp_path / "long.csv"
    f.write_text("time [s],ay [m/s^2],ax [m/s^2],az [m/s^2],speed [m/s]\n0,1,0,0,20\n1000000,1,0,0,20\n")
    lap = make_lap("default", 0.005, lap_file=f, quick=True)
    assert lap.duration == pytest.approx(1.0) and lap.n == 201


@pytest.mark.parametrize("value, message", [("abc", "is not a number"), ("-1", "must be a number of seconds > 0"),
                                            ("nan", "must be a number of seconds > 0")])
def test_lap_time_metadata_is_checked(capsys, tmp_path, value, message):
    f = tmp_path / "lap.csv"
    f.write_text(f"# lap_time_s: {value}\ntime [s],ay [m/s^2],ax [m/s^2],az [m/s^2],speed [m/s]\n"
                 "0,1,0,0,20\n1,1,0,0,20\n")
    rc, out, err = _cli(capsys, "lap", "show", f, "--json")
    assert rc == 2 and message in _one_line(err) and out == ""


# --- compilers and the build cache ---------------------------------------------------------------

needs_cc = pytest.mark.needs_cc  # skipped where no C compiler is found (conftest.py)


def test_a_compiler_that_writes_nothing_is_a_clear_error(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "true")
    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(tmp_path / "cache"))
    rc, out, err = _cli(capsys, "export-c", "quarter_car_2dof", "--quick", "--out", tmp_path / "q")
    assert rc == 2 and "wrote no output" in _one_line(err)
    assert not (tmp_path / "q").exists()


@needs_cc
def test_a_corrupt_library_in_the_build_cache_is_rebuilt(tmp_path, monkeypatch):
    import casadi as ca

    from damper_casadi.compiled.build import build_library, compiled

    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    f = ca.Function("square_plus", [x], [x * x + 1])
    lib, _ = build_library([f, f.forward(1), f.reverse(1)], "dc_square_plus")
    lib.write_bytes(b"not a shared library")  # a truncated or corrupted cache entry
    g = compiled(f)
    assert float(g(3.0)) == 10.0
    assert lib.stat().st_size > 1000  # built again


@needs_cc
def test_a_truncated_library_or_source_in_the_build_cache_is_never_loaded(tmp_path, monkeypatch):
    """A library cut short would crash the process that dlopens it (a bus error, no message):
    its size and SHA-256 are checked against the build's record first, and the source too (an
    export copies it)."""
    import casadi as ca

    from damper_casadi.compiled.build import build_library

    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x")
    f = ca.Function("cube", [x], [x * x * x])
    lib, hit = build_library([f], "dc_cube")
    assert not hit and lib.with_suffix(".sha256").exists()
    assert build_library([f], "dc_cube") == (lib, True)
    data = lib.read_bytes()
    lib.write_bytes(data[: len(data) // 2])  # truncated in place: dlopen might still map it
    again, hit = build_library([f], "dc_cube")
    assert not hit and again.stat().st_size == len(data)
    src = lib.with_suffix(".c")
    src.write_text(src.read_text()[:100])
    assert build_library([f], "dc_cube")[1] is False
    assert ca.external("cube", str(lib))(2.0) == 8.0


@needs_cc
def test_an_export_into_a_folder_with_an_obstacle_changes_nothing(capsys, tmp_path):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "manifest.json").mkdir()  # a directory where the export writes a file
    (out / "keep.txt").write_text("mine")
    rc, _, err = _cli(capsys, "export-c", "quarter_car_2dof", "--quick", "--out", out)
    msg = _one_line(err)
    assert rc == 2 and "manifest.json" in msg and "not a regular file" in msg
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt", "manifest.json"]  # nothing half-replaced
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".exp")]  # no staging folder left


# --- run: all outputs at once ---------------------------------------------------------------------

def test_run_with_a_bad_lap_writes_nothing(capsys, tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    (res / "report.json").write_text('{"old": true}')
    bad = tmp_path / "bad.csv"
    bad.write_text("time [s],ay [m/s^2]\n0,1\n")
    rc, _, err = _cli(capsys, "run", "--quick", "--lap", bad, "--out", res)
    assert rc == 2 and "bad.csv" in _one_line(err)
    assert sorted(p.name for p in res.iterdir()) == ["report.json"]
    assert json.loads((res / "report.json").read_text()) == {"old": True}


def test_an_interrupted_run_leaves_the_old_outputs_alone(tmp_path, monkeypatch):
    import damper_casadi.fit.problem_file as problems
    from damper_casadi.pipeline import run_pipeline

    res = tmp_path / "res"
    res.mkdir()
    (res / "report.json").write_text('{"old": true}')

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(problems, "build_problem", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_pipeline(res, quick=True, stages=("tire_objective", "roll2_linear"))
    assert sorted(p.name for p in res.iterdir()) == ["report.json"]  # no new plot beside the old report
    assert json.loads((res / "report.json").read_text()) == {"old": True}


# --- outputs the system refuses --------------------------------------------------------------------

def test_an_output_under_a_file_is_a_one_line_error(capsys, tmp_path):
    (tmp_path / "afile").write_text("x")
    rc, _, err = _cli(capsys, "lap", "from-track", "FSG", "--out", tmp_path / "afile" / "lap.csv")
    assert rc == 2 and "is not a folder" in _one_line(err)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_standard_output_is_a_one_line_error():
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "damper_casadi.cli", "models"], stdout=full, stderr=subprocess.PIPE,
                           text=True, env={**os.environ})
    assert r.returncode == 2 and "No space left on device" in _one_line(r.stderr)
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("argv", [["solve", "full7_knee4", "--quick", "--out", ""],
                                  ["lap", "from-track", "FSG", "--out", ""]])
def test_an_empty_path_is_refused(capsys, argv):
    rc, _, err = _cli(capsys, *argv)
    assert rc == 2 and "--out is empty" in _one_line(err)


# --- multi-start says why starts failed -----------------------------------------------------------

def test_multistart_names_the_statuses_of_failed_starts():
    from damper_casadi.fit.problem import FreeParameter
    from damper_casadi.studies.multistart import MultiStartResult

    rows = [{"success": True, "status": "Solve_Succeeded", "objective": 1.0, "params": {"c": 1.0}},
            {"success": False, "status": "Solved_To_Acceptable_Level", "objective": 1.0, "params": {"c": 1.0}},
            {"success": False, "status": "Maximum_Iterations_Exceeded", "objective": 2.0, "params": {"c": 2.0}}]
    res = MultiStartResult("p", 0, free=(FreeParameter("c", 0.0, 10.0),), starts=rows,
                           optima=[{"objective": 1.0, "params": {"c": 1.0}, "count": 1}])
    assert res.failures() == {"Solved_To_Acceptable_Level": 1, "Maximum_Iterations_Exceeded": 1}
    table = res.format_table()
    assert "1 Solved_To_Acceptable_Level" in table and "only Solve_Succeeded starts count" in table
    assert res.to_dict()["failed_by_status"] == res.failures()
