"""The step is chosen, not refused (#35 item 1): dt = "auto" halves the step until its check
passes, says so in one line and records it; a fixed dt keeps the refusal with a fix the user can
follow (--dt on the command line); the check runs once per problem and car; an objective near
zero and a converged step are judged for what they are."""

import dataclasses
import math
import warnings

import pytest

from damper_casadi import FitProblem, build_problem, load_problem_spec
from damper_casadi.cli import main
from damper_casadi.errors import DamperCasadiError, StepError
from damper_casadi.fit import problem as problem_module
from damper_casadi.fit.problem import StepNote, pct
from damper_casadi.fit.problem_file import parse_dt
from damper_casadi.fit.transcription import term_differences


def _grip(upper, auto):
    """The bundled grip fit's quick lap with its damping bounds lifted to ``upper``: at 60 kN*s/m
    its mixed corner fails the 5 ms step (its objective terms 1253 % from half the step's on the
    minimum-time lap's first second; 30 kN*s/m passed there) and passes at 2.5 ms."""
    spec = load_problem_spec("full7_grip_knee4")
    free = {k: (lo, upper if hi == 12000.0 else hi, ini) for k, (lo, hi, ini) in spec.free.items()}
    return build_problem(dataclasses.replace(spec, free=free, compile="auto", dt_auto=auto), quick=True).checked()


def test_auto_halves_the_step_until_the_check_passes_says_so_once_and_records_it():
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        prob = _grip(60000.0, auto=True)
    notes = [str(w.message) for w in seen if issubclass(w.category, StepNote)]
    assert len(notes) == 1
    assert notes[0].startswith("problem 'full7_grip_knee4': radau2 at 5 ms is ") and \
        notes[0].endswith("at the mixed damping corner (each low-speed slope at its lower bound, each high-speed "
                          "slope at its upper): solving at 2.5 ms")
    assert prob.lap.dt == pytest.approx(0.0025) and prob.auto_step
    assert prob.steps_per_interval == 100  # the shooting interval stays 0.25 s
    step = prob.provenance()["step"]
    assert step["auto"] and step["first_s"] == 0.005 and step["chosen_s"] == pytest.approx(0.0025)
    assert step["floor_s"] == pytest.approx(0.000625) and len(step["halved_because"]) == 1
    # the lap is the same signal on the finer grid
    assert prob.lap.duration == pytest.approx(1.0) and prob.lap.n == 401


def test_a_fixed_dt_keeps_the_refusal_with_a_fix_the_user_can_follow():
    with pytest.raises(StepError) as e:
        _grip(60000.0, auto=False)
    msg = str(e.value)
    assert "the radau2 step of 5 ms is not accurate at the mixed damping corner" in msg
    assert '[lap] dt = "2.5 ms" in the problem file, or --dt 2.5ms on the command line' in msg
    assert 'dt = "auto", --dt auto' in msg and e.value.dt == 0.005


def test_the_floor_is_named_when_every_step_fails(monkeypatch):
    steps = []

    def failing(model, values, integrator, lap, roads, **kw):
        steps.append(lap.dt)
        raise StepError(f"problem 'x': fails at {lap.dt}", lap.dt, "is 3.0 % from half its step")

    monkeypatch.setattr(problem_module, "check_step_at", failing)
    monkeypatch.setattr(problem_module, "_STEP_CHECKS", {})
    monkeypatch.setattr(problem_module, "_TRUSTED_PASSES", set())
    with pytest.raises(StepError, match=r'halved the step from 5 ms to 0\.625 ms, the floor, and it still fails'):
        _grip(12000.0, auto=True)
    assert sorted(set(steps), reverse=True) == pytest.approx([0.005, 0.0025, 0.00125, 0.000625])


def test_the_step_check_runs_once_per_problem_and_car(monkeypatch):
    counted = []
    real = problem_module.check_step_at

    def counting(*a, **k):
        counted.append(1)
        return real(*a, **k)

    monkeypatch.setattr(problem_module, "check_step_at", counting)
    monkeypatch.setattr(problem_module, "_STEP_CHECKS", {})
    monkeypatch.setattr(problem_module, "_TRUSTED_PASSES", set())
    prob = _grip(12000.0, auto=True)
    first = len(counted)
    assert first >= 1
    # another start (a multi-start's Sobol point), a replace, a rebuild: the check is not done again
    moved = tuple(dataclasses.replace(f, initial=0.5 * (f.lower + f.upper)) for f in prob.free)
    dataclasses.replace(prob, free=moved)
    dataclasses.replace(prob, max_iter=7)
    _grip(12000.0, auto=True)
    assert len(counted) == first


def test_a_worker_takes_the_step_checks_its_parent_passed_and_checks_any_other_car(monkeypatch):
    from damper_casadi.studies.batch import ProblemRecipe

    monkeypatch.setattr(problem_module, "_STEP_CHECKS", {})
    monkeypatch.setattr(problem_module, "_TRUSTED_PASSES", set())
    recipe = ProblemRecipe("full7_knee4").frozen()
    recipe.build().checked()  # the parent: the check passes at 5 ms
    passed = problem_module.passed_step_checks()
    assert len(passed) == 1
    # a worker process: none of the parent's verdicts but those the recipe carries
    monkeypatch.setattr(problem_module, "_STEP_CHECKS", {})
    ran = []

    def counting(*a, **k):
        ran.append(1)
        return real(*a, **k)

    real = problem_module.check_step_at
    monkeypatch.setattr(problem_module, "check_step_at", counting)
    handed = dataclasses.replace(recipe, step_checks=passed)
    handed.build().checked()
    # a multi-start's window (the lap's first eighth) reads the same first second: the same check
    dataclasses.replace(handed, duration=9.0, report=False).build().checked()
    assert ran == []
    # another road under the same car is checked again, and so is another car
    dataclasses.replace(handed, road=(("seed", 2),)).build().checked()
    assert len(ran) >= 1
    ran.clear()
    dataclasses.replace(handed, fixed=(("Mb", 300.0),)).build().checked()
    assert len(ran) >= 1


@pytest.mark.parametrize("raw, match", [
    ("0", "a bare number has no unit"), ("-1", "a bare number has no unit"), ("5 kg", "is not a time"),
    ("0 s", "must be a positive time"), ("-1 ms", "must be a positive time"), ("abc", "cannot be read"),
])
def test_dt_values_that_are_refused(raw, match, capsys):
    with pytest.raises(DamperCasadiError, match=match):
        parse_dt(raw, "--dt")
    assert main(["solve", "full7_knee4", "--quick", f"--dt={raw}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("damper-casadi: error: --dt = ")
    assert main(["run", "--quick", f"--dt={raw}"]) == 2


def test_dt_values_that_are_read():
    assert parse_dt("auto", "--dt") == (0.005, True)
    assert parse_dt("AUTO", "--dt") == (0.005, True)
    assert parse_dt("2.5ms", "--dt") == (pytest.approx(0.0025), False)
    assert load_problem_spec("full7_knee4").dt_auto  # the bundled problems choose their step


def test_percentages_carry_two_significant_digits():
    # "differ by 0.001 (allowed 0.001)" was 0.00104 against 0.001
    assert [pct(x) for x in (0.00104, 0.0014, 0.028, 0.95)] == ["0.10 %", "0.14 %", "2.8 %", "95 %"]


def test_an_objective_near_zero_is_compared_against_its_start():
    # relative to a value of 1e-9 the two differ by 100 %; against 1 % of the start's 10 they agree
    d = term_differences({"a": 2e-9}, {"a": 1e-9}, {"a": 10.0})
    assert d["a"] == pytest.approx(1e-9 / 0.1)
    assert term_differences({"a": 1.01}, {"a": 1.0}, {"a": 10.0})["a"] == pytest.approx(0.01)


def _readme_files(tmp_path):
    """The README's own model, parameter and problem files of "Your own topology"."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text[text.index("## Your own topology"):]
    for name in ("my_quarter.py", "my_quarter.toml", "my_quarter_fit.toml"):
        block = section[section.index(f"File `{name}`:"):].split("```")[1]
        (tmp_path / name).write_text(block.split("\n", 1)[1])
    return tmp_path / "my_quarter_fit.toml"


def test_the_readme_quarter_car_chooses_its_step_on_its_own_objective(tmp_path):
    """The README's own quarter car (series spring, damper and inerter), whose objective is a
    model output (``[objective] output = "body_acc"``): the step check compares that output (it
    compared dW's stand-in, the model's first output, and passed 5 ms, after which the optimum
    moved 2.8 % at h/2); now 5 ms is refused when fixed and halved when auto, and the optimum is
    within 0.1 % at h/2 with no warning."""
    from damper_casadi.fit.problem_file import with_step

    spec = load_problem_spec(_readme_files(tmp_path))
    assert spec.dt_auto
    with pytest.raises(StepError, match=r"\|\|body_acc\|\|"):
        build_problem(with_step(spec, "5 ms"), quick=True).checked()
    fit = build_problem(spec, quick=True).checked()
    assert fit.lap.dt < 0.005 and fit.checked_output() == "body_acc"
    res = fit.solve()
    assert res.success and res.step_check["halving_rel_diff"] <= 1e-3 and not res.step_check.get("warning")
    assert res.options["dt"] == pytest.approx(res.provenance["step"]["chosen_s"])


def test_auto_solves_again_on_half_the_step_where_the_optimum_moves_at_h_over_2(tmp_path, monkeypatch):
    """halve_at_optimum: with the check before the solve passed by (monkeypatched away), the README
    quarter car's optimum at 5 ms moves 2.8 % at h/2; it is solved again on half the step from
    itself until it moves by less than 0.1 %."""
    spec = load_problem_spec(_readme_files(tmp_path))
    monkeypatch.setattr(FitProblem, "check_step", lambda self: None)
    fixed = dataclasses.replace(build_problem(spec, quick=True), auto_step=False)
    assert fixed.lap.dt == 0.005
    first = fixed.solve()
    assert first.success and first.step_check["halving_rel_diff"] > 1e-3 and first.step_check.get("warning")
    fit = dataclasses.replace(fixed, auto_step=True, halve_at_optimum=True)
    res = fit.solve()
    assert res.success and res.step_check["halving_rel_diff"] <= 1e-3 and not res.step_check.get("warning")
    chosen = res.provenance["step"]["chosen_s"]
    assert chosen < 0.005 and res.options["dt"] == pytest.approx(chosen)
    assert res.provenance["step"]["halved_because"][0].startswith("radau2 at 5 ms: the optimum's ||body_acc|| is ")
    # the start's value is on the final step (like for like with the optimum), and the plots' signals fit its grid
    finer = fit.at_step(chosen)
    assert res.initial_objective == pytest.approx(finer.objective(res.initial_params), rel=1e-9)
    assert len(next(iter(res.term_signals.values()))["initial"]) == res.trajectory.t.size
    assert res.iterations > first.iterations and math.isfinite(res.objective)


