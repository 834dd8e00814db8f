"""One setup for several events (#37 item 5): a fit over scenarios sharing the free parameters,
weighted or worst case, with the regret table."""

import json

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.errors import ParameterError
from damper_casadi.fit.problem_file import build_problem, load_problem_spec
from damper_casadi.fit.scenarios import ScenarioSpec

QUARTER = """
[problem]
name = "qc_events"
model = "quarter_car_2dof"
options = {{ damper = "linear" }}
aggregate = "{aggregate}"

[lap]
source = "straight"
speed = "15 m/s"
dt = "1 ms"

[road]
kind = "iso8608"
class = "C"
seed = 3

[free]
c = {{ lower = "50 N*s/m", upper = "6000 N*s/m", initial = "1500 N*s/m" }}

[solver]
transcription = "single_shooting"
integrator = "rk4"

[[scenario]]
name = "comfort"
weight = {w1}
objective = {{ kind = "comfort" }}

[[scenario]]
name = "holding"
weight = {w2}
objective = {{ kind = "road_holding" }}
"""


def _file(tmp_path, aggregate="weighted", w1=1.0, w2=1.0, extra=""):
    p = tmp_path / f"qc_{aggregate}.toml"
    p.write_text(QUARTER.format(aggregate=aggregate, w1=w1, w2=w2) + extra)
    return p


def _relative(problem, c, res):
    """Each scenario's relative regret at damping ``c``: against its own optimum in ``res``."""
    out = []
    for (_, _, p), row in zip(problem.scenarios, res.scenarios):
        p = p.checked()
        out.append(p.bound_objective().sense * (p.objective_value({"c": c}) - row["own"]) / abs(row["own"]))
    return np.array(out)


def test_the_bundled_events_problem_reads_three_scenarios_on_one_car():
    spec = load_problem_spec("full7_events_knee4")
    assert isinstance(spec, ScenarioSpec) and spec.aggregate == "weighted"
    names = [n for n, _, _ in spec.scenarios]
    assert names == ["lap_grip", "comfort", "skidpad"]
    by = {n: s for n, _, s in spec.scenarios}
    assert by["comfort"].lap_source == "straight" and by["comfort"].lap_speed == 15.0
    assert by["comfort"].road["class"] == "C" and by["lap_grip"].road["class"] == "B"  # the file's own [road]
    assert by["skidpad"].lap_source == "skidpad"
    assert all(s.free == spec.free and s.options == spec.options for s in by.values())
    back = ScenarioSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert back == spec and back.digest() == spec.digest()


def test_the_weighted_optimum_is_the_minimum_of_the_weighted_relative_objectives(tmp_path):
    problem = build_problem(load_problem_spec(_file(tmp_path, w1=1.0, w2=2.0)))
    res = problem.solve()
    assert res.success and res.status == "Solve_Succeeded"
    c = res.params["c"]
    own = {r["name"]: r["own_params"]["c"] for r in res.scenarios}
    assert min(own.values()) < c < max(own.values())  # a trade-off between the two optima
    w = np.array([1.0, 2.0])
    f = lambda x: float(w @ _relative(problem, x, res) / w.sum())  # noqa: E731
    for step in (0.98, 1.02):
        assert f(c) <= f(c * step) + 1e-12
    for r in res.scenarios:  # the joint optimum is no better for any scenario than its own
        assert r["regret_pct"] > -1e-6
    assert res.objective == pytest.approx(f(c), rel=1e-9)


def test_the_worst_case_optimum_balances_the_scenarios(tmp_path):
    problem = build_problem(load_problem_spec(_file(tmp_path, aggregate="worst")))
    res = problem.solve()
    assert res.success, res.status
    worst = max(_relative(problem, res.params["c"], res))
    # the minimax: no damping over the bounds has a better worst scenario (a scan of 25), and
    # between two opposing optima it balances them: their regrets are equal
    scan = [max(_relative(problem, c, res)) for c in np.geomspace(50.0, 6000.0, 25)]
    assert worst <= min(scan) + 1e-9
    r = _relative(problem, res.params["c"], res)
    assert abs(r[0] - r[1]) < 1e-6 and worst > 0
    for step in (0.99, 1.01):
        assert worst <= max(_relative(problem, res.params["c"] * step, res)) + 1e-12
    assert res.objective == pytest.approx(worst, rel=1e-9)


def test_solve_prints_the_regret_table_and_writes_it(tmp_path, capsys):
    rc = main(["solve", str(_file(tmp_path)), "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "scenario" in out and "regret" in out and "comfort" in out and "holding" in out
    d = json.loads((tmp_path / "out" / "qc_events.json").read_text())
    assert d["kind"] == "scenarios" and len(d["scenarios"]) == 2 and d["spec"]["kind"] == "scenarios"
    rc = main(["solve", str(_file(tmp_path)), "--starts", "2"])
    out, err = capsys.readouterr()
    assert rc == 2 and "has 2 scenarios: a multi-start takes a problem of one lap" in err


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('name = "holding"', 'name = "comfort"'), "each scenario needs its own name"),
    (lambda t: t.replace("weight = 2.0", "weight = -1"), "weight = -1; a positive number"),
    (lambda t: t.replace('aggregate = "weighted"', 'aggregate = "best"'), "aggregate = 'best'; allowed: weighted, worst"),
    (lambda t: t.replace('weight = 2.0', 'weight = 2.0\nlaps = 3'), r"unknown key\(s\) laps"),
    (lambda t: t.replace('source = "straight"', 'source = "slalom"'), "speed is a straight lap's"),
])
def test_bad_scenario_files_get_one_line(tmp_path, capsys, edit, message):
    import re

    p = _file(tmp_path, w2=2.0)
    p.write_text(edit(p.read_text()))
    rc = main(["solve", str(p)])
    out, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and re.search(message, err), err
    with pytest.raises(ParameterError):
        load_problem_spec(p)


def test_the_c_export_carries_each_scenarios_objective():
    """``export-c --problem`` of a multi-scenario file: every scenario's objective and gradient
    under its own name, each equal to that scenario's objective (its CasADi graph, the one the C
    is generated from; the C round trip of a problem's objective is tests/test_codegen.py's)."""
    from damper_casadi.codegen.export import _setup
    from damper_casadi.codegen.functions import problem_functions, problem_inputs

    *_, scenarios = _setup(None, None, "full7_events_knee4", None, None, None, True)
    assert [n for n, _ in scenarios] == ["lap_grip", "comfort", "skidpad"]
    for name, p in scenarios:
        obj, grad = problem_functions(p, prefix=f"lib_{name}_")
        assert obj.name == f"lib_{name}_objective" and grad.name == f"lib_{name}_objective_gradient"
        ins = problem_inputs(p)
        value = float(obj.function(*(ins[k] for k in ("theta", "U", "u_last", "x0"))))
        # (the graph takes the NLP's own implicit step, the value the converged one: the step
        # check holds them within 1e-3; they agree to about 1e-7 here)
        assert value == pytest.approx(p.objective_value(), rel=1e-4), name
