"""Multi-start, design sweeps and their backends (serial, local processes, Dask), resume."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.fit.problem import FreeParameter
from damper_casadi.studies.batch import ProblemRecipe
from damper_casadi.studies.design_sweep import load_sweep, run_sweep
from damper_casadi.studies.multistart import SAME_OPTIMUM, cluster, multistart, reaches_best, sobol_starts


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, *capsys.readouterr()


def test_sobol_starts_inside_bounds_and_reproducible():
    free = (FreeParameter("a", 10.0, 3000.0), FreeParameter("b", 0.01, 0.5))
    s1, s2, s3 = sobol_starts(free, 16, 7), sobol_starts(free, 16, 7), sobol_starts(free, 16, 8)
    assert s1 == s2 != s3
    x = np.array([[s["a"], s["b"]] for s in s1])
    assert np.all(x[:, 0] > 10) and np.all(x[:, 0] < 3000) and np.all(x[:, 1] > 0.01) and np.all(x[:, 1] < 0.5)
    # low discrepancy: every quarter of each axis gets a quarter of the points
    for j, (lo, hi) in enumerate([(10, 3000), (0.01, 0.5)]):
        counts = np.histogram(x[:, j], bins=4, range=(lo, hi))[0]
        assert list(counts) == [4, 4, 4, 4]


def test_cluster_counts_basins_and_merges_flat_valleys():
    free = (FreeParameter("c1", 0.0, 100.0), FreeParameter("vt", 0.0, 1.0))
    rows = [
        {"success": True, "objective": 5.0, "params": {"c1": 50.0, "vt": 0.2}},
        {"success": True, "objective": 5.0, "params": {"c1": 50.0, "vt": 0.2 + SAME_OPTIMUM / 4}},
        {"success": True, "objective": 5.0, "params": {"c1": 50.0, "vt": 0.8}},  # flat along vt
        {"success": True, "objective": 7.0, "params": {"c1": 10.0, "vt": 0.5}},  # another optimum
        {"success": False, "objective": float("nan"), "params": {}},
    ]
    plain = cluster(rows, free)
    assert [o["count"] for o in plain] == [2, 1, 1]

    def objective(p):  # flat in vt, a ridge between c1 = 10 and c1 = 50
        return 5.0 if p["c1"] == 50.0 else 9.0

    merged = cluster(rows, free, objective)
    assert [(o["objective"], o["count"]) for o in merged] == [(5.0, 3), (7.0, 1)]


def test_the_best_is_the_problems_own_start_where_that_ends_lower():
    """The solve from the problem's own start is no Sobol start (the basins leave it out), but
    where it ends below every start's optimum it is the best found, said so (a screened
    multi-start lost the knee6 optimum its own start reaches: the window did not separate it)."""
    from damper_casadi.studies.multistart import MultiStartResult, reaches_best

    free = (FreeParameter("c1", 0.0, 100.0),)
    optima = [{"objective": 5.0, "params": {"c1": 50.0}, "count": 3, "objective_sense": 1}]
    lower = {"success": True, "objective": 4.5, "params": {"c1": 20.0}, "status": "Solve_Succeeded"}
    res = MultiStartResult("p", 0, free=free, optima=optima, from_initial=lower)
    assert res.best["objective"] == 4.5 and res.best["params"] == {"c1": 20.0} and res.best["from_initial"]
    assert res.best["count"] == 0 and reaches_best(res, lower)
    assert res.to_dict()["best"] == {"objective": 4.5, "params": {"c1": 20.0}}
    higher = {**lower, "objective": 5.5}
    assert MultiStartResult("p", 0, free=free, optima=optima, from_initial=higher).best is optima[0]
    failed = {**lower, "success": False}
    assert MultiStartResult("p", 0, free=free, optima=optima, from_initial=failed).best is optima[0]
    assert MultiStartResult("p", 0, free=free, optima=[], from_initial=lower).best["objective"] == 4.5
    grip = [{"objective": 1.10, "params": {"c1": 50.0}, "count": 2, "objective_sense": -1}]  # maximised
    more = {**lower, "objective": 1.12, "objective_sense": -1}
    assert MultiStartResult("p", 0, free=free, optima=grip, from_initial=more).best["objective"] == 1.12
    assert MultiStartResult("p", 0, free=free, optima=grip, from_initial={**more, "objective": 1.0}).best is grip[0]


@pytest.mark.slow
def test_multistart_16_finds_the_32_start_optimum_that_the_thesis_start_misses(tmp_path):
    """The 6-parameter knee problem (Table 5.3) with the thesis's numerics on the short lap, in
    local processes. On the minimum-time lap's first second it has three local optima (measured:
    10,936.903 N from 4 of 32 starts, 10,939.021 from 2, 10,939.221 from 26); the thesis's start
    lands in the commonest, 0.02 % above the best, which 16 starts find."""
    from conftest import thesis_settings_problem

    from damper_casadi.studies.batch import shared_pool

    recipe = ProblemRecipe(str(thesis_settings_problem("full7_knee6", tmp_path)), quick=True)
    with shared_pool():  # both on the same two workers
        m16 = multistart(recipe, 16, seed=0, workers=2)
        m32 = multistart(recipe, 32, seed=1, workers=2)
    assert m16.failed == 0 and m32.failed == 0
    assert sum(o["count"] for o in m32.optima) == 32 and len(m32.optima) >= 2
    b16, b32 = m16.best, m32.best
    assert b16["objective"] == pytest.approx(b32["objective"], rel=1e-7)
    prob = recipe.build()
    assert reaches_best(m32, {"success": True, **b16}, prob.objective)
    assert m16.from_initial["status"] == "Solve_Succeeded"
    assert not m16.initial_reaches_best and not m32.initial_reaches_best
    assert 0 < m16.from_initial["objective"] / b16["objective"] - 1 < 1e-3


def test_multistart_of_a_built_problem_runs_serially():
    from damper_casadi import load_problem

    prob = load_problem("half4_linear", quick=True)
    with pytest.raises(Exception, match="solved serially"):
        multistart(prob, 3, backend="processes")
    res = multistart(prob, 3, seed=2)
    assert len(res.starts) == 3 and len(res.optima) == 1 and res.optima[0]["count"] == 3
    assert res.initial_reaches_best
    d = res.to_dict()
    assert set(d["best"]) == {"objective", "params"} and set(d["from_initial"]) == {"objective", "params",
                                                                                          "status"}


def test_worker_processes_get_one_blas_and_one_sweep_thread(monkeypatch):
    """The processes a batch starts take a core each: inside ``_one_blas_thread`` one BLAS thread
    and one compiled-sweep thread (a Gauss-Newton fit's tangent sweep then runs after its forward
    sweep, not beside it), where the user has not chosen; outside, the problem's own threads."""
    import dataclasses

    from damper_casadi.fit.transcription import SWEEP_THREADS_ENV, sweep_threads
    from damper_casadi.studies.batch import _one_blas_thread

    monkeypatch.delenv(SWEEP_THREADS_ENV, raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    prob = ProblemRecipe("full7_knee4", quick=True).build()
    assert prob.threads == 2 and sweep_threads(prob) == 2
    with _one_blas_thread():
        assert os.environ[SWEEP_THREADS_ENV] == "1" and os.environ["OPENBLAS_NUM_THREADS"] == "1"
        assert sweep_threads(prob) == 1
    assert SWEEP_THREADS_ENV not in os.environ and sweep_threads(prob) == 2
    monkeypatch.setenv(SWEEP_THREADS_ENV, "4")  # a cap, not a count: the problem's 2 stay 2
    with _one_blas_thread():
        assert sweep_threads(prob) == 2 and sweep_threads(dataclasses.replace(prob, threads=8)) == 4


def test_a_short_laps_sweeps_compile_at_O0_but_a_screens_windows_load_the_whole_laps():
    """The quick lap's sweeps (compiled by the problem's own choice) build at -O0; a multi-start's
    window (compiled = True, an eighth of the lap) takes the whole lap's -O2 libraries, which are in
    the cache before its screen (at -O0 a window ran slower and compiled its own: 34 -> 62 s)."""
    import dataclasses

    from damper_casadi.fit.transcription import SHORT_LAP_CFLAGS, sweep_cflags

    quick = ProblemRecipe("full7_knee6", quick=True).build()
    assert quick.lap.n - 1 < quick.COMPILE_FROM_STEPS and sweep_cflags(quick) == SHORT_LAP_CFLAGS == ("-O0",)
    assert sweep_cflags(dataclasses.replace(quick, compiled=True)) == ()
    window = ProblemRecipe("full7_knee6", duration=8.0, compiled=True).build()
    assert window.lap.n - 1 < window.COMPILE_FROM_STEPS and sweep_cflags(window) == ()


@pytest.mark.parametrize("problem", ["full7_knee4", "full7_asym_knee"])
def test_a_window_solve_reports_its_optimum_only_and_the_same_optimum(problem):
    """A screen's window solve (``report = False``: ProblemRecipe and FitProblem) is the fit of
    a full solve: the same status, iterations and parameters, with no trajectory, step check or
    modes, and the result says it is the optimum only. Its objective terms are the NLP's own
    step's, the full result's the converged re-simulation's: 1.5e-7 apart on knee4's quick lap
    (CasADi's virtual machine: the step's fixed frozen-Jacobian Newton iterations), to rounding
    on asym_knee's (compiled with the Gauss-Newton Hessian: every step iterated to 1e-12)."""
    full = ProblemRecipe(problem, quick=True).build().solve()
    light_recipe = ProblemRecipe(problem, quick=True, report=False)
    light = light_recipe.build().solve()
    assert light_recipe.build().report is False and full.success and light.success
    assert (light.status, light.iterations) == (full.status, full.iterations)
    for k, v in full.params.items():
        assert light.params[k] == pytest.approx(v, rel=1e-9), k
    rel = 1e-9 if light.options["compiled"] else 1e-5
    for k, v in full.terms.items():
        assert light.terms[k] == pytest.approx(v, rel=rel), k
    assert light.objective == pytest.approx(full.objective, rel=rel)
    assert light.trajectory is None and light.step_check == {} and light.modes == {}
    assert light.options["report"] == "the optimum only" and "report" not in full.options
    assert full.trajectory is not None and full.step_check and full.modes


def test_a_rows_progress_text_is_its_value_or_why_it_has_none():
    from damper_casadi.studies.batch import row_objective

    assert row_objective({"objective": 1234.56789, "objective_label": "||dW|| [N]"}) == "||dW|| = 1234.57 N"
    assert row_objective({"objective": 1.05964, "objective_label": "grip [g]"}, 3) == "grip = 1.06 g"
    failed = {"objective": float("nan"), "objective_label": "||dW|| [N]", "error": "its input file 'a.toml' is gone"}
    assert row_objective(failed) == "no ||dW||: its input file 'a.toml' is gone"
    assert row_objective({"objective": float("nan"), "error": ""}) == "||dW|| = nan N"  # no reason to give


def test_a_batch_row_checks_its_optimum_without_simulating_its_start(monkeypatch):
    """A batch's row (a multi-start's whole-lap solve, a sweep's point) keeps the optimum's
    values only: its fit (``report = "checked"``) simulates the optimum and checks its step as a
    full result does (a failed check fails the row), and does not simulate the start; the row is
    the full solve's to rounding. A bad ``report`` is refused by name."""
    from damper_casadi.errors import DamperCasadiError
    from damper_casadi.fit.problem import REPORT_CHECKED
    from damper_casadi.fit.transcription import Transcription
    from damper_casadi.studies.batch import Task, solve_task

    calls = []
    real = Transcription._start_simulated
    monkeypatch.setattr(Transcription, "_start_simulated", lambda self, start: calls.append(1) or real(self, start))
    recipe = ProblemRecipe("full7_knee4", quick=True)
    row = solve_task(Task("a", recipe))
    assert calls == [] and row["success"] and row["status"] == "Solve_Succeeded"
    prob = recipe.build()
    checked = dataclasses.replace(prob, report=REPORT_CHECKED).solve()
    assert calls == [] and checked.step_check["pass"] and checked.trajectory is not None
    assert checked.initial_trajectory is None and checked.modes == {}
    assert checked.options["report"] == "the optimum and its step check (the start not simulated)"
    full = prob.solve()
    assert calls == [1] and "report" not in full.options
    assert row["objective"] == pytest.approx(full.objective, rel=1e-9)
    assert checked.objective == pytest.approx(full.objective, rel=1e-9)
    for k, v in full.terms.items():
        assert row["terms"][k] == pytest.approx(v, rel=1e-9), k
    with pytest.raises(DamperCasadiError, match=r"report = 'all'; allowed: True, False, \"checked\""):
        dataclasses.replace(prob, report="all")


def test_a_screened_multistart_solves_one_start_per_window_optimum():
    """half4_linear (one damping coefficient, one optimum) on an 8 s lap: every start solved on
    the lap's first second, one of them on the whole lap for the one optimum found there, the
    others merged into it; the same best as solving every start."""
    from damper_casadi.studies.multistart import SCREEN_FRACTION

    recipe = ProblemRecipe("half4_linear", duration=8.0)
    lines = []
    full = multistart(recipe, 5, seed=4, backend="serial")
    screened = multistart(recipe, 5, seed=4, backend="serial", progress=lines.append, screen=True)
    into = [r for r in screened.starts if r.get("screened_into")]
    assert len(into) == 4 and screened.failed == 0
    assert screened.optima[0]["count"] == 5 and len(screened.optima) == 1
    assert screened.best["objective"] == pytest.approx(full.best["objective"], rel=1e-9)
    assert all(r["initial_params"] != r["params"] for r in into)  # a merged row keeps its own Sobol start
    assert any(f"on the lap's first {SCREEN_FRACTION * 8:.3g} s" in m for m in lines)
    assert any("1 distinct optima there; 1 solved on the whole lap, 4 merged" in m for m in lines)
    # the problem's own start is solved on the whole lap in the screen's batch, before the screen's rows
    own = [k for k, m in enumerate(lines) if m.startswith("[initial] the problem's own start on the whole lap")]
    screen_end = next(k for k, m in enumerate(lines) if m.startswith("screen: "))
    assert len(own) == 1 and own[0] < screen_end
    assert screened.from_initial["objective"] == pytest.approx(full.from_initial["objective"], rel=1e-9)


def test_window_optima_the_window_cannot_resolve_are_one():
    """The screen's clustering (SCREEN_SAME_OBJECTIVE): two window optima 2e-5 apart with no
    barrier above 1e-4 between them are one there, and two for the whole lap's clustering
    (SAME_OBJECTIVE); a barrier higher than the screen's tolerance keeps them apart."""
    from damper_casadi.fit.problem import FreeParameter
    from damper_casadi.studies.multistart import SAME_OBJECTIVE, SCREEN_SAME_OBJECTIVE, cluster

    free = (FreeParameter("c", 0.0, 10.0, 5.0),)
    rows = [{"success": True, "objective": 1.0, "params": {"c": 2.0}},
            {"success": True, "objective": 1.00002, "params": {"c": 8.0}}]

    def valley(bump):
        return lambda p: 1.00002 + bump * (1 - abs(p["c"] - 5.0) / 3.0)

    assert len(cluster(rows, free, valley(5e-5), SCREEN_SAME_OBJECTIVE)) == 1
    assert len(cluster(rows, free, valley(5e-5), SAME_OBJECTIVE)) == 2
    assert len(cluster(rows, free, valley(5e-4), SCREEN_SAME_OBJECTIVE)) == 2
    merged = cluster(rows, free, valley(0.0), SCREEN_SAME_OBJECTIVE)
    assert merged[0]["count"] == 2 and merged[0]["params"] == {"c": 2.0}  # the better one's
    # the screen takes each window optimum's rows from the clustering itself, best first (the
    # first is solved on the whole lap, the others merged into it): no midpoint simulated again
    keyed = [{**rows[1], "key": "b"}, {**rows[0], "key": "a"}, {**rows[0], "params": {"c": 2.001}, "key": "c"},
             {"success": False, "objective": float("nan"), "params": {}, "key": "d"}]
    calls = []

    def counted(p):
        calls.append(p)
        return valley(0.0)(p)

    merged = cluster(keyed, free, counted, SCREEN_SAME_OBJECTIVE, members=True)
    assert [o["members"] for o in merged] == [["a", "c", "b"]] and merged[0]["count"] == 3 and len(calls) == 1
    assert "members" not in cluster(keyed, free, counted, SCREEN_SAME_OBJECTIVE)[0]


def test_ctrl_c_in_a_screen_says_that_its_window_solves_are_not_kept(capsys, tmp_path, monkeypatch):
    """A Ctrl-C while the screen runs: the line says where it stopped, that the window solves
    are not kept, and that nothing is (no whole-lap solve had finished); exit 130."""
    from damper_casadi import interrupt
    from damper_casadi.studies import batch

    def stopped(tasks, **kw):
        raise interrupt.Interrupted("interrupted after 0 of 5 fit(s): the workers were stopped")

    monkeypatch.setattr(batch, "run_tasks", stopped)
    try:
        rc, out, err = _cli(capsys, "solve", "half4_linear", "--starts", "4", "--screen", "--out", tmp_path / "ms")
    finally:
        interrupt.reset()
    assert rc == 130
    assert err.splitlines()[-1] == (
        "damper-casadi: interrupted during the screen after 0 of 4 window solves (a screen's window solves are not "
        "kept): the workers were stopped; no whole-lap solve had finished, so nothing is kept (--resume starts again)")
    assert list((tmp_path / "ms").iterdir()) == []


def test_cli_screen_needs_starts_and_says_when_it_is_skipped(capsys):
    rc, out, err = _cli(capsys, "solve", "half4_linear", "--quick", "--screen")
    assert rc == 2 and "--screen screens the starts of a multi-start: give --starts N too" in err
    rc, out, err = _cli(capsys, "solve", "half4_linear", "--quick", "--starts", "4", "--serial", "--screen", "--json")
    assert rc == 0 and "screen skipped: it needs at least 4 starts and a lap of at least 8 s" in err
    assert json.loads(out)["optima"][0]["count"] == 4


def test_cli_solve_starts_json(capsys):
    rc, out, err = _cli(capsys, "solve", "half4_linear", "--quick", "--starts", "3", "--seed", "4", "--serial",
                        "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert {"best", "optima", "from_initial"} <= set(d)
    assert d["optima"][0]["count"] == 3 and set(d["best"]["params"]) == {"c"}


SWEEP = """
[sweep]
name = "k"
problem = "half4_linear"
quick = true

[grid]
k = ["20 kN/m", "30 kN/m", "40 kN/m", "50 kN/m"]
"""


def _rows(summary):
    return [(r["point"], r["c [N*s/m]"], r["objective"], r["status"]) for r in summary["rows"]]


def test_sweep_rows_identical_serial_processes_and_dask(tmp_path):
    f = tmp_path / "k.toml"
    f.write_text(SWEEP)
    spec = load_sweep(f)
    serial = run_sweep(spec, tmp_path / "s", backend="serial")
    procs = run_sweep(spec, tmp_path / "p", backend="processes", workers=2)
    dask = run_sweep(spec, tmp_path / "d", backend="dask", workers=2)
    assert serial["succeeded"] == 4
    for other in (procs, dask):
        for a, b in zip(_rows(serial), _rows(other)):
            assert a[0] == b[0] and a[3] == b[3] == "Solve_Succeeded"
            assert b[1] == pytest.approx(a[1], rel=1e-9) and b[2] == pytest.approx(a[2], rel=1e-12)
    assert (tmp_path / "s" / "sweep.csv").read_text().splitlines()[0].startswith("point,k [N/m],c [N*s/m]")
    assert (tmp_path / "s" / "sweep.png").stat().st_size > 10_000
    # the optimum moves with the spring rate: a real sweep, not four copies
    assert len({round(r[1], 3) for r in _rows(serial)}) == 4


@pytest.mark.slow
def test_killed_worker_loses_no_finished_rows_and_resume_completes(tmp_path):
    f = tmp_path / "k.toml"
    f.write_text(SWEEP.replace('problem = "half4_linear"', 'problem = "full7_linear"').replace(
        'k = ["20 kN/m", "30 kN/m", "40 kN/m", "50 kN/m"]',
        'kf = ["20 kN/m", "24 kN/m", "28 kN/m", "32 kN/m", "36 kN/m", "40 kN/m", "44 kN/m", "48 kN/m"]'))
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "damper_casadi.cli", "sweep", str(f), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = out / "rows.jsonl"
    deadline = time.time() + 240
    first = None
    while time.time() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_text().strip():
            first = json.loads(journal.read_text().splitlines()[0])
            break
        time.sleep(0.05)
    assert first is not None, "no row finished"
    os.kill(first["worker_pid"], signal.SIGKILL)  # that worker is busy with its next point
    stdout, stderr = proc.communicate(timeout=240)
    before = [json.loads(x) for x in journal.read_text().splitlines()]
    finished = {r["key"]: r for r in before if r["success"]}
    assert proc.returncode == 1, stderr
    assert first["key"] in finished
    assert any(r["status"] == "worker_died" for r in before), stderr
    assert len(finished) < 8
    r = subprocess.run(cmd + ["--resume", "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["succeeded"] == 8
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    solved_again = rows[len(before):]
    # resume solved only the points that had not finished, and left the finished rows as they were
    assert {x["key"] for x in solved_again}.isdisjoint(finished)
    assert len(solved_again) == 8 - len(finished)
    for x in d["rows"]:
        assert x["success"] is True
    by_point = {x["point"]: x for x in d["rows"]}
    for r in finished.values():
        assert by_point[r["point"]]["objective"] == r["objective"]


@pytest.mark.parametrize("text, message", [
    ('[sweep]\nproblem = "half4_linear"\n[grid]\nzz = ["1 m"]\n', "'zz' is not a parameter of model"),
    ('[sweep]\nproblem = "half4_linear"\n[grid]\nk = ["1 m"]\n', "[grid] k = '1 m'"),
    ('[sweep]\nproblem = "half4_linear"\n', "exactly one of [grid] or [sample]"),
    ('[sweep]\nproblem = "nosuch"\n[grid]\nk = ["1 N/m"]\n', "unknown problem 'nosuch'"),
    ('[sweep]\nproblem = "half4_linear"\nstarts = 0\n[grid]\nk = ["1 N/m"]\n', "starts = 0"),
    ('[sweep]\nproblem = "half4_linear"\n[sample]\nn = 4\nk = { lower = "3 N/m", upper = "1 N/m" }\n',
     "lower 3 must be below upper 1"),
])
def test_bad_sweep_files(capsys, tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc, out, err = _cli(capsys, "sweep", f, "--out", tmp_path / "o")
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_sample_sweep_and_existing_output_refused(capsys, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nname = "h"\nproblem = "half4_linear"\nquick = true\n'
                 '[sample]\nn = 3\nseed = 5\nh = { lower = "0.25 m", upper = "0.35 m" }\n')
    spec = load_sweep(f)
    hs = [p["h"] for p in spec.points]
    assert len(hs) == 3 and all(0.25 < h < 0.35 for h in hs) and hs == [p["h"] for p in load_sweep(f).points]
    rc, out, err = _cli(capsys, "sweep", f, "--out", tmp_path / "o", "--serial", "--json")
    assert rc == 0, err
    assert json.loads(out)["succeeded"] == 3
    rc, out, err = _cli(capsys, "sweep", f, "--out", tmp_path / "o", "--serial")
    assert rc == 2 and "--resume" in err


def test_linked_grid_dimension_sets_inputs_together(tmp_path, capsys):
    f = tmp_path / "l.toml"
    f.write_text('[sweep]\nname = "springs"\nproblem = "full7_linear"\nquick = true\n[grid]\n'
                 'springs = [{ kf = "20 kN/m", kr = "22 kN/m" }, { kf = "30 kN/m", kr = "33 kN/m" }]\n'
                 '"road.class" = ["A", "C"]\n')
    spec = load_sweep(f)
    assert spec.axes == (("kf", "kr"), ("road.class",)) and len(spec.points) == 4
    assert spec.points[0] == {"kf": 20000.0, "kr": 22000.0, "road.class": "A"}
    summary = run_sweep(spec, tmp_path / "o", backend="serial")
    assert summary["succeeded"] == 4
    rows = summary["rows"]
    assert [r["kr [N/m]"] for r in rows] == [22000.0, 22000.0, 33000.0, 33000.0]
    # a rougher road loads the tyres more
    assert rows[1]["objective"] > rows[0]["objective"]
    bad = tmp_path / "b.toml"
    bad.write_text('[sweep]\nproblem = "full7_linear"\n[grid]\nkf = ["1 N/m"]\n'
                   's = [{ kf = "2 N/m", kr = "3 N/m" }]\n')
    rc, out, err = _cli(capsys, "sweep", bad, "--out", tmp_path / "o2")
    assert rc == 2 and "kf is swept twice" in err


def test_resume_does_not_trust_rows_of_another_definition(tmp_path, capsys):
    """A resumed sweep whose problem changed (its bounds) re-solves the points instead of
    reusing rows solved for the old problem; a torn journal tail is cut, not glued onto."""
    prob = tmp_path / "p.toml"
    prob.write_text('[problem]\nname = "p"\nmodel = "half_car_4dof"\n[free]\n'
                    'c = { lower = "100 N*s/m", upper = "3000 N*s/m" }\n')
    sw = tmp_path / "s.toml"
    sw.write_text('[sweep]\nname = "s"\nproblem = "p.toml"\nquick = true\n[grid]\nk = ["20 kN/m", "30 kN/m"]\n')
    spec = load_sweep(sw)
    first = run_sweep(spec, tmp_path / "o", backend="serial")
    assert first["succeeded"] == 2
    opt = [r["c [N*s/m]"] for r in first["rows"]]
    # a tighter upper bound below both optima (measured 1045 and 893 N*s/m): the old rows must not come back
    prob.write_text(prob.read_text().replace('upper = "3000 N*s/m"', 'upper = "500 N*s/m", initial = "300 N*s/m"'))
    with open(tmp_path / "o" / "rows.jsonl", "a") as f:
        f.write('{"key": "torn')
    msgs = []
    again = run_sweep(load_sweep(sw), tmp_path / "o", backend="serial", resume=True, progress=msgs.append)
    assert any("another definition" in m for m in msgs)
    assert again["succeeded"] == 2
    assert all(r["c [N*s/m]"] <= 500 * (1 + 1e-9) for r in again["rows"]) and min(opt) > 500
    lines = (tmp_path / "o" / "rows.jsonl").read_text().splitlines()
    assert all(json.loads(x) for x in lines) and len(lines) == 4


def test_batches_in_a_shared_pool_run_on_the_same_workers():
    """shared_pool (a multi-start's screen, then its whole-lap solves): the second batch runs
    on the workers the first started; outside one, every batch starts its own."""
    from fixtures_data import SlowTask, slow_row

    from damper_casadi.studies import batch

    def pids():
        # (a second each: longer than one worker's start can lag the other's, so both take one)
        return {r["pid"] for r in batch.run_tasks([SlowTask("a", "a", 1.0), SlowTask("b", "b", 1.0)],
                                                   backend="processes", workers=2, fn=slow_row)}

    with batch.shared_pool():
        first, second = pids(), pids()
        # a worker that dies breaks the pool for good: its row says so, the next batch starts anew
        died = batch.run_tasks([SlowTask("d", "die", 0.0)], backend="processes", workers=2, fn=slow_row)
        after = pids()
    assert len(first) == 2 and second == first
    assert died[0]["status"] == "worker_died" and len(after) == 2 and not after & first
    assert not pids() & (first | after)  # those workers ended with the context


def test_a_batch_on_worker_processes_says_how_far_it_is_between_rows(monkeypatch):
    """The heartbeat (search's lap fits): a line at least every HEARTBEAT_S while tasks run,
    with what is done, what is running and an estimate once one row is in."""
    from fixtures_data import SlowTask, slow_row

    from damper_casadi.studies import batch

    monkeypatch.setattr(batch, "HEARTBEAT_S", 0.3)
    lines: list[str] = []
    tasks = [SlowTask("a", "first", 1.2), SlowTask("b", "second", 1.2)]
    rows = batch.run_tasks(tasks, backend="processes", workers=1, fn=slow_row, heartbeat=lines.append)
    assert [r["key"] for r in rows] == ["a", "b"]
    assert any(line.startswith("0 of 2 done after") and "running: first" in line and "no estimate" in line
               for line in lines)
    assert any(line.startswith("1 of 2 done after") and "running: second" in line and "left at the rate so far"
               in line for line in lines)
    assert batch.progress_line(3, 8, ["a", "b"], 65.0) == \
        "3 of 8 done after 1 min 5 s; running: a, b; about 1 min 48 s left at the rate so far"
