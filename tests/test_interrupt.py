"""Ctrl-C loses nothing and leaves nothing running (#35 item 3): SIGINT to the command's process
group (what a terminal's Ctrl-C sends) mid-solve stops ``run`` and ``solve --starts`` within
seconds (not asserted: timings are the benchmarks' business), exit 130, one line, no traceback, no child process left; ``run`` keeps the stages that
finished and ``run --resume`` finishes with the numbers of an uninterrupted run."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

pytestmark = pytest.mark.skipif(os.name != "posix", reason="process groups and SIGINT are POSIX")


def _start(args, cwd):
    p = subprocess.Popen([sys.executable, "-m", "damper_casadi", *args], cwd=cwd, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: list[str] = []

    def read():
        for line in p.stderr:
            lines.append(line.rstrip("\n"))

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return p, lines, t


def _interrupt_when(p, lines, marker, limit=600.0, twice=False, settle=1.0):
    t0 = time.time()
    while not any(marker in x for x in lines):
        assert p.poll() is None, "\n".join(lines[-20:])
        assert time.time() - t0 < limit, f"'{marker}' never came:\n" + "\n".join(lines[-20:])
        time.sleep(0.05)
    time.sleep(settle)  # into the solve
    before = list(lines)
    sent = time.time()
    os.killpg(p.pid, signal.SIGINT)
    if twice:  # an impatient user
        time.sleep(0.2)
        try:
            os.killpg(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
    p.wait(timeout=60)
    return time.time() - sent, before


def _left(pgid):
    time.sleep(3.0)  # a child ended by its parent may take a moment to go
    out = subprocess.run(["ps", "-eo", "pid=,pgid="], capture_output=True, text=True).stdout.split("\n")
    return [x for x in out if x.split() and x.split()[1] == str(pgid)]


def _check_stop(p, lines, reader):
    reader.join(10)
    assert p.returncode == 130, "\n".join(lines[-20:])
    assert not any("Traceback" in x for x in lines), "\n".join(lines)
    assert lines[-1].startswith("damper-casadi: interrupted")
    assert _left(p.pid) == []


@pytest.mark.slow
def test_ctrl_c_stops_run_keeps_the_finished_stages_and_resume_finishes_them(tmp_path, quick_run):
    # (--no-confidence: the bands are not what this is about, and cost a third of each run)
    p, lines, reader = _start(["run", "--quick", "--no-confidence", "--out", "out"], tmp_path)
    _, before = _interrupt_when(p, lines, "[5/8] full7_knee6")
    _check_stop(p, lines, reader)
    assert "kept in out/" in lines[-1] and "--resume" in lines[-1]
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    kept = [r["name"] for r in report["stages"]]
    assert report["interrupted"] is True
    assert kept == ["tire_objective", "roll2_linear", "half4_linear", "full7_linear"]  # knee6 was interrupted
    assert not any("[6/8]" in x for x in lines)  # no stage after the interrupt was started
    for stage in kept[1:]:
        assert (tmp_path / "out" / f"{stage}.json").is_file() and (tmp_path / "out" / f"{stage}.png").is_file()
    assert not (tmp_path / "out" / "full7_knee6.json").exists()
    assert json.loads((tmp_path / "out" / "full7_linear.json").read_text()).get("confidence") is None

    r = subprocess.run([sys.executable, "-m", "damper_casadi", "run", "--quick", "--no-confidence", "--out", "out",
                        "--resume", "--json"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "roll2_linear: kept from the interrupted run" in r.stderr
    resumed = {s["name"]: s for s in json.loads(r.stdout)["stages"]}
    rc, out, err, _ = quick_run  # the uninterrupted run (its confidence bands do not move the optima)
    assert rc == 0, err[-3000:]
    whole = {s["name"]: s for s in json.loads(out)["stages"]}
    assert list(resumed) == list(whole)
    for name, s in whole.items():
        assert resumed[name]["status"] == s["status"] == "Solve_Succeeded"
        if name != "tire_objective":
            assert resumed[name]["objective"] == pytest.approx(s["objective"], rel=1e-6), name


@pytest.mark.slow
def test_ctrl_c_stops_a_multistart_ends_its_workers_and_resume_keeps_its_starts(tmp_path):
    # full7_linear in CasADi's virtual machine (about a second a start on two workers): compiled, its
    # quick starts take 0.3 s each and all seven can end before a Ctrl-C sent at the second one lands
    from damper_casadi.fit.problem_file import problem_path

    text = problem_path("full7_linear").read_text()
    assert 'compile = "always"' in text
    (tmp_path / "full7_linear.toml").write_text(text.replace('compile = "always"', 'compile = "never"'))
    problem = str(tmp_path / "full7_linear.toml")
    p, lines, reader = _start(["solve", problem, "--quick", "--starts", "6", "--out", "ms"], tmp_path)
    _interrupt_when(p, lines, "[2/7]", settle=0.2)
    _check_stop(p, lines, reader)
    assert "the workers were stopped" in lines[-1] and "--resume" in lines[-1]
    journal = tmp_path / "ms" / "full7_linear_starts.jsonl"
    kept = [json.loads(x)["key"] for x in journal.read_text().splitlines()]
    assert 2 <= len(kept) < 7
    r = subprocess.run([sys.executable, "-m", "damper_casadi", "solve", problem, "--quick", "--starts", "6",
                        "--out", "ms", "--resume", "--json"], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"resume: {len(kept)} of 7 starts from" in r.stderr
    assert f"[{len(kept) + 1}/7]" in r.stderr and "[1/7]" not in r.stderr  # the kept starts are not solved again
    d = json.loads(r.stdout)
    assert len(d["starts"]) == 6 and d["best"] is not None


#: a solve still running well after its third iteration: the quick comfort fit's L-BFGS iterations
#: in CasADi's virtual machine (the quick knee4 and knee6 fits run compiled, under a second in all)
SLOW_SOLVE = ["solve", "full7_comfort_wk_knee4", "--quick"]


def test_ctrl_c_during_one_solve_is_the_stop_of_the_command(tmp_path):
    p, lines, reader = _start(SLOW_SOLVE, tmp_path)
    _interrupt_when(p, lines, "iteration   3")
    _check_stop(p, lines, reader)
    assert lines[-1] == "damper-casadi: interrupted during the solve of problem 'full7_comfort_wk_knee4'"


def test_ctrl_c_twice_is_one_stop(tmp_path):
    p, lines, reader = _start(SLOW_SOLVE, tmp_path)
    _interrupt_when(p, lines, "iteration   3", twice=True)
    _check_stop(p, lines, reader)
    assert sum(x.startswith("damper-casadi: interrupted") for x in lines) == 1
    from damper_casadi import interrupt

    # the handler itself: a second interrupt while stopping is ignored, not a second exception
    interrupt.reset()
    with pytest.raises(KeyboardInterrupt):
        interrupt._handler(signal.SIGINT, None)
    assert interrupt.requested()
    interrupt._handler(signal.SIGINT, None)  # no exception: the stop goes on
    interrupt.reset()


def _report_sigint(q):
    q.put(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)


def test_a_child_started_in_children_ignore_sigint_ignores_it_from_its_start():
    """A spawned child inherits an ignored SIGINT (so a Ctrl-C during its imports prints no
    traceback: a full run's background build showed one); the parent's handler comes back."""
    import multiprocessing

    from damper_casadi import interrupt

    ctx = multiprocessing.get_context("spawn")
    # as a command has it (an xdist worker ignores SIGINT, and its children inherit that anyway)
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        results = []
        for inside in (True, False):
            q = ctx.Queue()
            p = ctx.Process(target=_report_sigint, args=(q,))
            if inside:
                with interrupt.children_ignore_sigint():
                    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
                    p.start()
            else:
                p.start()
            results.append(q.get(timeout=60))
            p.join(60)
        assert results == [True, False]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, outer)


def test_a_ctrl_c_that_surfaces_as_another_error_inside_a_solve_is_the_interrupt(monkeypatch):
    """A KeyboardInterrupt raised while C code runs can come out as another exception (NumPy's
    conversion of a CasADi DM: "SystemError: ... returned a result with an exception set"):
    with the interrupt flag set, the solve's stop is the interrupt, with its message; without
    it, the error is the error."""
    from damper_casadi import interrupt, load_problem
    from damper_casadi.fit.problem import FitProblem

    prob = load_problem("half4_linear", quick=True)

    def ctrl_c_inside(self, progress):
        interrupt.request()
        raise SystemError("<function DM.__array__> returned a result with an exception set")

    monkeypatch.setattr(FitProblem, "_solve_polished", ctrl_c_inside)
    interrupt.reset()
    try:
        with pytest.raises(interrupt.Interrupted, match="interrupted during the solve of problem 'half4_linear'"):
            prob.solve()
    finally:
        interrupt.reset()

    def plain_error(self, progress):
        raise SystemError("a real one")

    monkeypatch.setattr(FitProblem, "_solve_polished", plain_error)
    with pytest.raises(SystemError, match="a real one"):
        prob.solve()


def test_the_command_line_takes_any_error_after_a_ctrl_c_for_the_interrupt(monkeypatch, capsys):
    """Outside a solve (a multi-start's clustering, a sweep's table) an error raised after Ctrl-C
    is its consequence: one line, exit 130, no traceback; without Ctrl-C it is raised."""
    import argparse
    import signal

    from damper_casadi import cli, interrupt

    def after_ctrl_c(args):
        interrupt.request()
        raise SystemError("returned a result with an exception set")

    def plain(args):
        raise SystemError("a real one")

    class Parser:
        func = after_ctrl_c

        def parse_args(self, argv):
            return argparse.Namespace(func=type(self).func)

    monkeypatch.setattr(cli, "build_parser", Parser)
    try:
        assert cli._main([]) == 130
        assert capsys.readouterr().err == "damper-casadi: interrupted\n"
    finally:
        interrupt.reset()
        signal.signal(signal.SIGINT, signal.default_int_handler)
    Parser.func = plain
    with pytest.raises(SystemError, match="a real one"):
        cli._main([])
