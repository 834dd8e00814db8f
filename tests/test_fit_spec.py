"""One description of a fit (#36): a FitSpec round-trips, building a problem simulates nothing,
and a result file rebuilds its fit alone (the problem file edited or deleted, the lap CSV gone)."""

import json
import math
import warnings
from pathlib import Path

import pytest

from damper_casadi.cli import main
from damper_casadi.fit.problem_file import build_problem, load_problem_spec, problem_names
from damper_casadi.fit.rebuild import RebuildNote, problem_from_result
from damper_casadi.fit.spec import FitSpec

PROBLEM = """
[problem]
name = "roll_own"
model = "roll_2dof"
params = "unm_fsae_2007"
options = {{ damper = "linear", inerters = false }}

[lap]
source = "lap.csv"
dt = "{dt}"

[road]
kind = "none"

[free]
c = {{ lower = "10 N*s/m", upper = "10000 N*s/m", initial = "1500 N*s/m" }}

[solver]
steps_per_interval = 20
transcription = "single_shooting"
integrator = "{integrator}"
"""


@pytest.mark.parametrize("name", problem_names())
def test_every_bundled_spec_round_trips_through_json(name):
    from damper_casadi.fit.scenarios import ScenarioSpec

    spec = load_problem_spec(name)
    cls = ScenarioSpec if isinstance(spec, ScenarioSpec) else FitSpec  # several events: a spec per scenario
    back = cls.from_dict(json.loads(json.dumps(spec.to_dict())), "test")
    assert back == spec
    assert back.digest() == spec.digest()


def test_problem_files_and_the_spec_share_their_defaults(tmp_path):
    """A problem file without [solver] keys gets the spec's declared defaults, nothing else."""
    import dataclasses

    p = tmp_path / "p.toml"
    p.write_text('[problem]\nmodel = "roll_2dof"\n[lap]\nsource = "slalom"\n[free]\nc = { lower = "10 N*s/m", '
                 'upper = "10000 N*s/m" }\n')
    spec = load_problem_spec(p)
    for f in dataclasses.fields(FitSpec):
        if f.name in ("integrator", "transcription", "newton_iterations", "tol", "max_iter", "hessian",
                      "steps_per_interval", "polish", "threads", "compile", "initial_state", "step_derivatives"):
            assert getattr(spec, f.name) == f.default, f.name
    assert (spec.integrator, spec.transcription) == ("radau2", "single_shooting")


def test_building_and_replacing_a_problem_simulates_nothing(monkeypatch):
    """The step check is a stage of solve (cached), not of building: a multi-start's set-up
    builds its problem and one copy per start without a simulation; the check runs once."""
    import dataclasses
    import sys

    import damper_casadi.fit.problem as fp

    sim = sys.modules["damper_casadi.simulate"]  # (the module, whatever the package's name holds)

    calls = []
    real = sim.simulate
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: calls.append(1) or real(*a, **k))
    fp._STEP_CHECKS.clear()
    monkeypatch.setattr(fp, "_TRUSTED_PASSES", set())
    spec = dataclasses.replace(load_problem_spec("roll2_linear"), integrator="radau2")  # (RK4's check is modal)
    prob = build_problem(spec, quick=True)
    copies = [dataclasses.replace(prob, free=prob.started_at({"c": c})) for c in (500.0, 2000.0, 8000.0)]
    assert calls == [], "building or replacing a FitProblem ran a simulation"
    checked = [c.checked() for c in copies]
    first = len(calls)
    assert first > 0  # the check simulated (h and h/2 at the stiffest corner) ...
    assert [c.checked() for c in copies] == checked and len(calls) == first  # ... once, then from its cache
    assert all(c.lap.dt == checked[0].lap.dt for c in checked)


def _fit(tmp_path: Path, capsys) -> tuple[Path, dict]:
    from damper_casadi.inputs.roads import slalom_lap

    slalom_lap(duration=1.5, dt=0.005).to_csv(tmp_path / "lap.csv")
    (tmp_path / "own.toml").write_text(PROBLEM.format(dt="5 ms", integrator="rk4"))
    rc = main(["solve", str(tmp_path / "own.toml"), "--out", str(tmp_path / "fit"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    path = tmp_path / "fit" / "roll_own.json"
    return path, json.loads(path.read_text())


def test_a_result_rebuilds_its_fit_after_the_problem_file_is_edited_and_deleted(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path, res = _fit(tmp_path, capsys)
    assert res["spec"]["integrator"] == "rk4" and res["spec"]["dt"] == 0.005 and res["lap_csv"]["name"] == "lap.csv"
    assert {"damper_casadi", "casadi", "python", "numpy"} <= set(res["environment"])
    # the problem file edited: another integrator and step
    (tmp_path / "own.toml").write_text(PROBLEM.format(dt="2.5 ms", integrator="radau2"))
    with pytest.warns(RebuildNote, match="problem file .* has changed since the fit"):
        prob = problem_from_result(res, path)
    assert (prob.integrator, prob.lap.dt) == ("rk4", 0.005)
    assert math.isclose(prob.objective(res["params"]), res["objective"], rel_tol=1e-9)
    rc = main(["export-c", "--fitted", str(path), "--out", str(tmp_path / "exp"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    man = json.loads((Path(json.loads(out)["out"]) / "manifest.json").read_text())
    assert man["integrator"] == "rk4" and man["lap"]["dt_s"] == 0.005, man
    assert man["lap"]["steps"] == res["options"]["samples"] - 1
    assert "has changed since the fit" in err
    # the problem file and the lap CSV deleted: the export and the same fit again still work
    (tmp_path / "own.toml").unlink()
    (tmp_path / "lap.csv").unlink()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        prob = problem_from_result(res, path)
    notes = [str(w.message) for w in seen if issubclass(w.category, RebuildNote)]
    assert any("problem file" in n and "is gone" in n for n in notes), notes
    assert any("lap file" in n and "copy of the lap" in n for n in notes), notes
    assert math.isclose(prob.objective(res["params"]), res["objective"], rel_tol=1e-9)
    rc = main(["export-c", "--fitted", str(path), "--out", str(tmp_path / "exp2")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    rc = main(["damper-table", str(path), "--units", "si"])  # the README's other follow-up
    out, err = capsys.readouterr()
    assert rc == 0 and "velocity [m/s]" in out, err
    rc = main(["solve", str(path), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    again = json.loads(out)
    assert again["options"]["integrator"] == "rk4" and again["options"]["dt"] == 0.005
    assert math.isclose(again["objective"], res["objective"], rel_tol=1e-6)
    assert math.isclose(again["params"]["c"], res["params"]["c"], rel_tol=1e-4)


def test_a_changed_model_file_is_refused_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path, res = _fit(tmp_path, capsys)
    spec = dict(res["spec"])
    fake = tmp_path / "my_car.py"
    fake.write_text("# a model file\n")
    spec["digests"] = spec["digests"] + [[str(fake), "0" * 64]]
    with pytest.raises(Exception, match=r"its model file '.*my_car\.py' has changed since the fit"):
        problem_from_result({**res, "spec": spec}, path)


def test_solve_a_result_refuses_changes_and_warm_starts_another(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path, res = _fit(tmp_path, capsys)
    rc = main(["solve", str(path), "--dt", "1 ms"])
    out, err = capsys.readouterr()
    assert rc == 2 and "--dt cannot change a result's fit" in err and "--from" in err
    rc = main(["solve", str(tmp_path / "own.toml"), "--from", str(path), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "starting c at the optimum of" in err
    d = json.loads(out)
    assert math.isclose(d["initial_params"]["c"], res["params"]["c"], rel_tol=1e-12)
    assert d["iterations"] <= res["iterations"]


def test_an_old_result_without_a_spec_says_so(tmp_path):
    from damper_casadi.errors import DamperCasadiError

    old = {"name": "roll2_linear", "model": "roll_2dof", "success": True, "status": "Solve_Succeeded",
           "params": {"c": 1.0}, "objective_dW_N": 2.0}  # the fields of a result file of 0.2
    with pytest.raises(DamperCasadiError, match="holds no fit spec .* solve its problem again"):
        problem_from_result(old, tmp_path / "old.json")
    with pytest.raises(DamperCasadiError, match=r"x\.json': not a fit's result \(name, model, success, status"):
        problem_from_result({"format": 9}, tmp_path / "x.json")


def test_a_frozen_recipe_carries_its_spec_to_the_workers(tmp_path):
    """A study's recipe reads its problem file once (``frozen``): what a worker builds from it
    (after a pickle, as a process pool sends it) is that spec, whatever the file says later."""
    import pickle

    from damper_casadi.studies.batch import ProblemRecipe
    from damper_casadi.studies.multistart import start_definition

    src = Path(load_problem_spec("roll2_linear").path).read_text()
    p = tmp_path / "roll.toml"
    p.write_text(src)
    recipe = ProblemRecipe(str(p), quick=True).frozen()
    key = start_definition(recipe, 4, 0, False)
    p.write_text(src.replace('upper = "10000 N*s/m"', 'upper = "8000 N*s/m"'))
    worker = pickle.loads(pickle.dumps(recipe.with_starts({"c": 500.0})))
    prob = worker.build()
    assert prob.free[0].upper == 10000.0 and prob.free[0].initial == 500.0
    assert prob.spec.digests == recipe.base.digests  # the digests of the file it was read from
    fresh = ProblemRecipe(str(p), quick=True)
    assert fresh.build().free[0].upper == 8000.0
    assert start_definition(fresh, 4, 0, False) != key  # a journal keyed on the spec sees the edit


def test_a_result_file_loads_as_a_typed_result_and_writes_the_same(tmp_path, capsys, monkeypatch):
    from damper_casadi.fit.result import FitResult

    monkeypatch.chdir(tmp_path)
    path, res = _fit(tmp_path, capsys)
    back = FitResult.from_dict(json.loads(path.read_text()), str(path))
    assert json.loads(json.dumps(back.to_dict())) == json.loads(path.read_text())
    assert back.objective == res["objective"] and back.spec["integrator"] == "rk4"
    old = {k: v for k, v in res.items() if k not in ("objective", "initial_objective")}
    old.update(objective_dW_N=res["objective"], initial_objective_dW_N=res["initial_objective"])
    assert FitResult.from_dict(old).objective == res["objective"]  # a file of 0.2
    with pytest.raises(Exception, match=r"old\.json: not a fit's result \(name, status"):
        FitResult.from_dict({"model": "m", "success": True, "params": {}, "objective": 1.0}, "old.json")


def test_simulate_from_the_front_door_is_callable_whatever_was_imported_first():
    """``damper_casadi.simulate`` names a module and the function: both ways of importing it
    give something that simulates."""
    import importlib

    import damper_casadi

    importlib.import_module("damper_casadi.simulate")
    from damper_casadi import Model, simulate
    from damper_casadi.fit.problem_file import make_lap, make_roads

    m = Model.load("quarter_car_2dof")
    lap = make_lap("quick", 0.005)
    tr = simulate(m, lap, make_roads({}, lap, m))
    assert tr.x.shape == (lap.n, m.dynamics.nx)
    import damper_casadi.simulate as sim

    assert hasattr(sim, "Trajectory") and callable(damper_casadi.simulate)
