"""``damper-casadi show`` and ``compare`` (#39 item 3, in part): a result file read again, and
results side by side with what differs in their specs and their damper curves in one figure."""

import json

import pytest

from damper_casadi.cli import main


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    """roll2_linear on its quick lap, as bundled and with h = 0.3 m; half4_linear (another model)."""
    base = tmp_path_factory.mktemp("fits")
    for folder, argv in (("a", ["roll2_linear"]), ("b", ["roll2_linear", "--set", "h=0.3 m"]),
                         ("c", ["half4_linear"])):
        assert main(["solve", *argv, "--quick", "--out", str(base / folder), "--json"]) == 0
    return base


def test_show_prints_the_table_modes_and_the_spec(fits, capsys):
    rc, out, err = _cli(capsys, "show", fits / "b" / "roll2_linear.json")
    assert rc == 0, err
    assert "roll2_linear (roll_2dof): Solve_Succeeded" in out and "||dW||" in out
    assert "fitted with: model roll_2dof" in out and "--set h" in out and "solved by: damper_casadi" in out
    rc, out, err = _cli(capsys, "show", fits / "a" / "roll2_linear.json", "--json")
    assert rc == 0 and json.loads(out)["spec"]["integrator"] == "rk4"


def test_compare_lists_what_differs_and_draws_the_curves(fits, capsys, tmp_path):
    a, b = fits / "a" / "roll2_linear.json", fits / "b" / "roll2_linear.json"
    rc, out, err = _cli(capsys, "compare", a, b, "--plot", tmp_path / "cmp.png", "--json")
    assert rc == 0, err
    c = json.loads(out)
    assert c["spec_differences"] == {"fixed.h": [None, 0.3], "overrides.h": [None, 0.3]}
    assert set(c["parameters"]) == {"c"} and not c["models_differ"]
    ra, rb = (json.loads(p.read_text()) for p in (a, b))
    assert c["terms"]["||dW||"] == [ra["objective"], rb["objective"]]
    assert (tmp_path / "cmp.png").stat().st_size > 10_000
    rc, out, err = _cli(capsys, "compare", a, a)
    assert rc == 0 and "spec differences: none (the same fit description)" in out


def test_compare_of_other_models_says_so_and_a_single_file_is_refused(fits, capsys):
    rc, out, err = _cli(capsys, "compare", fits / "a" / "roll2_linear.json", fits / "c" / "half4_linear.json")
    assert rc == 0, err
    assert "models differ: compared on the parameters, terms and modes they share" in out
    assert "model" in out.split("spec differences")[1]  # the spec names the two models
    rc, out, err = _cli(capsys, "compare", fits / "a" / "roll2_linear.json")
    assert rc == 2 and "give at least two result files" in err and err.count("\n") == 1


def test_show_of_a_file_that_is_not_a_result(tmp_path, capsys):
    p = tmp_path / "x.json"
    p.write_text('{"rows": []}')
    rc, out, err = _cli(capsys, "show", p)
    assert rc == 2 and "not a fit's result" in err and str(p) in err
