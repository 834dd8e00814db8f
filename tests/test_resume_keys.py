"""#25 item 2: a resumed sweep or Pareto front is keyed on the contents of every file that
reaches its numbers -- the problem, a parameter file and each file of its [set] base chain, the
problem's lap CSV and the .tir tyres its objective names -- not on their paths, so an edited
file never brings back rows solved from the old one. (No solve here: the keys alone.)"""

import pytest
from fixtures_data import TIR

from damper_casadi.fit.problem_file import input_files, load_problem_spec
from damper_casadi.inputs.lapsim import default_lap
from damper_casadi.studies.design_sweep import definition_hash, load_sweep
from damper_casadi.studies.pareto import ParetoSpec


@pytest.fixture
def definition(tmp_path):
    (tmp_path / "sets").mkdir()
    (tmp_path / "sets" / "root.toml").write_text('[set]\nbase = "unm_fsae_2007"\n')
    (tmp_path / "car.toml").write_text('[set]\nbase = "sets/root.toml"\n')
    (tmp_path / "front.tir").write_text(TIR)
    default_lap().window(0.0, 2.0).to_csv(tmp_path / "lap.csv")
    (tmp_path / "p.toml").write_text(
        '[problem]\nname = "p"\nmodel = "full_car_7dof"\nparams = "car.toml"\n'
        'options = { damper = "knee", inerters = false }\n'
        '[lap]\nsource = "lap.csv"\n'
        '[free]\nc1f = { lower = "100 N*s/m", upper = "3000 N*s/m" }\n'
        '[objective]\nkind = "grip"\nfront_tyre = "front.tir"\n')
    (tmp_path / "s.toml").write_text('[sweep]\nname = "s"\nproblem = "p.toml"\nquick = true\n[grid]\n'
                                     'kf = ["20 kN/m", "30 kN/m"]\n')
    return tmp_path


def _keys(d):
    return (definition_hash(load_sweep(d / "s.toml")),
            ParetoSpec(problem=str(d / "p.toml"), objectives=("grip", "comfort"), quick=True).definition_hash())


def test_every_file_the_problem_reads_is_in_its_inputs(definition):
    d = definition
    names = [p.name for p in input_files(load_problem_spec(d / "p.toml"))]
    assert names == ["p.toml", "car.toml", "root.toml", "lap.csv", "front.tir"]


@pytest.mark.parametrize("changed", ["car.toml", "sets/root.toml", "lap.csv", "front.tir"])
def test_an_edited_input_file_changes_both_journal_keys(definition, changed):
    d = definition
    before = _keys(d)
    assert _keys(d) == before  # the same contents, the same keys
    f = d / changed
    text = f.read_text()
    f.write_text(text.replace("PDY1 = 1.5", "PDY1 = 1.4") if changed.endswith(".tir") else
                 text + ("\n# edited\n" if not changed.endswith(".csv") else ""))
    if changed.endswith(".csv"):  # a lap of the same name and length, other samples
        default_lap().window(1.0, 3.0).to_csv(f)
    after = _keys(d)
    assert after[0] != before[0] and after[1] != before[1], changed


def test_a_front_keeps_the_problems_own_term_options(definition):
    """#25: pareto built its terms with the kinds' defaults, so a problem's .tir tyres were
    silently replaced by the bundled ones; the front's recipes now carry the problem's term,
    its tyre file as an absolute path (a worker in another folder reads the same file)."""
    from damper_casadi.fit.objectives import term_from_dict
    from damper_casadi.studies.pareto import _recipe

    d = definition
    spec = ParetoSpec(problem=str(d / "p.toml"), objectives=("grip", "comfort"), quick=True)
    recipe = _recipe(spec, "grip", ("comfort", None, 1.2), None)
    (grip,) = recipe.objective
    assert dict(grip)["front_tyre"] == str(d / "front.tir")
    assert term_from_dict(dict(grip)).front_tyre == str(d / "front.tir")
    assert dict(recipe.term_bounds[0][0]) == {"kind": "comfort"}  # no comfort term in the problem: defaults
