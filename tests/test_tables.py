"""#24 item 1: results as tables -- DataFrames with units in the column names, Parquet beside
the CSV, a lap in and out of pandas -- and a clear error where pandas is missing."""

import json
import sys

import numpy as np
import pytest

pd = pytest.importorskip("pandas")  # the [tables] extra; the test extra installs it, so CI runs these

from damper_casadi import DamperCasadiError  # noqa: E402
from damper_casadi.fit.problem_file import load_problem  # noqa: E402
from damper_casadi.inputs.lap import Lap  # noqa: E402
from damper_casadi.tables import to_dataframe  # noqa: E402


@pytest.fixture(scope="module")
def fit():
    return load_problem("half4_linear", quick=True).solve()


def test_a_trajectory_as_a_dataframe_has_its_units_and_its_numbers(fit):
    df = to_dataframe(fit)
    tr = fit.trajectory
    assert df.index.name == "t [s]" and np.array_equal(df.index.to_numpy(), tr.t)
    assert {"dW [N]", "tyre_l.load [N]", "damper_l.velocity [m/s]", "input.ay [m/s^2]"} <= set(df.columns)
    assert any(c.endswith("[rad]") for c in df.columns)  # the roll coordinate
    assert np.linalg.norm(df["dW [N]"]) == pytest.approx(fit.trajectory.dW_norm, rel=1e-15)
    head, data = tr.columns()
    assert list(df.columns) == head[1:] and np.array_equal(df.to_numpy(), data[:, 1:])
    assert df.attrs["method"] == tr.method


def test_solve_out_writes_the_trajectory_as_csv_and_parquet(tmp_path, capsys):
    pq = pytest.importorskip("pyarrow.parquet")
    from damper_casadi.cli import main

    assert main(["solve", "half4_linear", "--quick", "--out", str(tmp_path)]) == 0
    assert "half4_linear_trajectory.parquet" in capsys.readouterr().out
    table = pq.read_table(tmp_path / "half4_linear_trajectory.parquet")
    csv = pd.read_csv(tmp_path / "half4_linear_trajectory.csv")
    assert table.column_names == list(csv.columns)
    np.testing.assert_array_equal(table.column("dW [N]").to_numpy(), csv["dW [N]"].to_numpy())
    d = json.loads((tmp_path / "half4_linear.json").read_text())
    assert np.linalg.norm(csv["dW [N]"]) == pytest.approx(d["objective"], rel=1e-6)


def test_a_lap_goes_through_a_dataframe_and_back_unchanged(tmp_path):
    from damper_casadi.fit.problem_file import make_lap

    lap = make_lap("default", 0.005, quick=True)
    df = lap.to_dataframe()
    assert df.index.name == "time [s]" and "ay [m/s^2]" in df.columns and df.attrs["name"] == lap.name
    back = Lap.from_dataframe(df)
    for ch in ("t", "ay", "ax", "az", "speed"):
        np.testing.assert_array_equal(getattr(back, ch), getattr(lap, ch))
    assert back.name == lap.name and back.lap_time == lap.lap_time


def test_a_dataframe_in_other_units_is_converted_and_a_bad_one_refused_by_column():
    t = np.arange(0, 1, 0.01)
    df = pd.DataFrame({"time [ms]": t * 1000, "speed [km/h]": 72.0, "ax [g]": 0.0, "ay [g]": 1.0, "az [g]": 0.0})
    lap = Lap.from_dataframe(df, name="mine")
    assert lap.name == "mine" and lap.speed[0] == pytest.approx(20.0) and lap.ay[0] == pytest.approx(9.80665)
    assert lap.t[-1] == pytest.approx(0.99)
    with pytest.raises(DamperCasadiError, match=r"DataFrame 'mine': missing column\(s\) az"):
        Lap.from_dataframe(df.drop(columns="az [g]"), name="mine")
    with pytest.raises(DamperCasadiError, match="column 'ay' row 1: 'nan' is not finite"):
        Lap.from_dataframe(df.assign(**{"ay [g]": [1.0, np.nan] + [1.0] * (t.size - 2)}), name="mine")


def test_multistart_and_sweep_tables():
    from damper_casadi.studies.multistart import multistart_problem

    ms = multistart_problem(load_problem("half4_linear", quick=True), 2, seed=3)
    df = to_dataframe(ms)
    assert len(df) == len(ms.starts) and {"start.c", "params.c", "objective", "status"} <= set(df.columns)
    assert set(df["status"]) == {"Solve_Succeeded"} and df.attrs["problem"] == "half4_linear"
    summary = {"name": "k", "rows": [{"point": 0, "params": {"c": 1.0}, "status": "Solve_Succeeded"},
                                     {"point": 1, "params": {"c": 2.0}, "status": "Solve_Succeeded"}]}
    sw = to_dataframe(summary)
    assert list(sw["params.c"]) == [1.0, 2.0] and sw.attrs["name"] == "k"
    with pytest.raises(DamperCasadiError, match="a dict with 'rows'"):
        to_dataframe({"x": 1})
    with pytest.raises(DamperCasadiError, match="int is not a result the library tabulates"):
        to_dataframe(3)


def test_without_pandas_the_error_says_what_to_install(fit, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(DamperCasadiError, match=r"needs pandas: pip install 'damper-casadi\[tables\]'"):
        fit.trajectory.to_dataframe()
    with pytest.raises(DamperCasadiError, match="needs pandas"):
        to_dataframe(fit)


def test_a_search_report_is_a_table_of_its_networks():
    """``to_dataframe(run_search(...))`` (#36): a row per screened network, the lap fit's
    columns beside the ones fitted on the lap."""

    from damper_casadi.studies.topology_search import load_search, run_search

    spec = load_search("smith_wang_quarter", networks="c,c|b", screen_only=True)
    report = run_search(spec)
    df = to_dataframe(report)
    assert list(df["network"]) == [r["network"] for r in report["screen"]] and len(df) == 2
    assert "value" in df.columns and df.attrs["search"] == "smith_wang_quarter"
    fake = {**report, "lap": {"rows": [{"network": report["screen"][0]["network"], "objective": 1.5, "rank": 1,
                                        "params": {"c": 2.0}}]}}
    df = to_dataframe(fake)
    assert df["lap.objective"].iloc[0] == 1.5 and df["lap.params.c"].iloc[0] == 2.0
    assert np.isnan(df["lap.objective"].iloc[1])


def test_the_studies_results_are_typed_and_read_back(tmp_path):
    """run_sweep / run_pareto / run_search return SweepResult / ParetoResult / SearchResult (#36
    item 3): from_dict of what they wrote gives them back (old keys renamed), format_table is
    what the command line prints, to_dataframe tabulates them."""
    from damper_casadi.studies.results import ParetoResult, SearchResult, SweepResult
    from damper_casadi.studies.topology_search import load_search, run_search

    report = run_search(load_search("smith_wang_quarter", networks="c,c|b", screen_only=True))
    assert isinstance(report, SearchResult) and "b|c" in report.format_table()
    back = SearchResult.from_dict(json.loads(json.dumps(report)))
    assert back == report and len(back.to_dataframe()) == 2
    sweep = {"name": "k", "problem": "roll2_linear", "points": 2, "succeeded": 2, "failed": 0, "dimensions": ["k"],
             "files": ["sweep.csv"], "out": str(tmp_path),
             "rows": [{"point": 0, "k": 1.0, "status": "Solve_Succeeded", "objective_dW_N": 5.0,
                       "objective_label": "||dW||"},
                      {"point": 1, "k": 2.0, "status": "Solve_Succeeded", "objective": 4.0,
                       "objective_label": "||dW||"}]}
    s = SweepResult.from_dict(sweep)
    assert s["rows"][0]["objective"] == 5.0  # a row of 0.2, read with today's key
    text = s.format_table()
    assert text.splitlines()[0].startswith("sweep k: 2/2 points solved") and "k=2" in text
    assert list(s.to_dataframe()["objective"]) == [5.0, 4.0]
    front = {"problem": "p", "labels": ["a", "b"], "units": ["N", "g"], "points": 1, "converged": 1,
             "non_dominated": 1, "files": [], "rows": [{"point": 0, "a": 1.0, "b": 2.0, "status": "Solve_Succeeded",
                                                        "dominated": False}]}
    assert "a [N]" in ParetoResult.from_dict(front).format_table()
    with pytest.raises(DamperCasadiError, match="not a Pareto front summary \\(it has no labels"):
        ParetoResult.from_dict({"problem": "p"}, "f.json")
