"""Clicks for the car (#37 item 3): the search agrees with an exhaustive evaluation, a map of the
wrong law is refused, and the relaxation interpolates only inside the maps."""

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.dyno.damper_map import DamperMap, read_map
from damper_casadi.errors import InputDataError
from damper_casadi.fit.problem_file import load_problem
from damper_casadi.studies.clicks import click_search


def _knee_map(c1s, c2s, vt=0.05, names=("bump_click", "rebound_click")):
    """A 2-adjuster knee map: c1 from the first adjuster's values, c2 from the second's."""
    table = np.array([[[c1, c2, vt] for c2 in c2s] for c1 in c1s], dtype=float)
    return DamperMap("knee", ("c1", "c2", "vt"), ("N*s/m", "N*s/m", "m/s"), names,
                     (tuple(float(i) for i in range(len(c1s))), tuple(float(i) for i in range(len(c2s)))),
                     (False, False), table, np.zeros((len(c1s), len(c2s))))


@pytest.fixture(scope="module")
def quick_knee4():
    return load_problem("full7_knee4", quick=True).checked()


def test_the_relaxation_and_local_search_find_the_exhaustive_best(quick_knee4):
    front = _knee_map([600.0, 1500.0, 3000.0], [300.0, 900.0, 2000.0])
    rear = _knee_map([500.0, 2600.0], [400.0, 2500.0])
    maps = {"front": front, "rear": rear}
    every = click_search(quick_knee4, maps, exhaustive_limit=10**6)
    assert every.method == "exhaustive" and len(every.ranked) == every.combinations == 36
    sense = every.objective["sense"]
    objs = [r["objective"] for r in every.ranked]
    assert objs == sorted(objs, key=lambda j: sense * j)  # best first
    found = click_search(quick_knee4, maps, exhaustive_limit=0)
    assert found.method == "relaxation" and len(found.ranked) < 36  # it did not evaluate them all
    best, got = every.ranked[0], found.ranked[0]
    assert (got["front"], got["rear"]) == (best["front"], best["rear"])
    assert got["objective"] == pytest.approx(best["objective"], rel=1e-9)
    # the relaxed optimum lies inside the maps and is no worse than the best grid combination
    relaxed = found.relaxation["clicks"]
    assert all(0.0 <= x <= 2.0 for x in relaxed["front"].values())
    assert all(0.0 <= x <= 1.0 for x in relaxed["rear"].values())
    assert sense * found.relaxation["objective"] <= sense * best["objective"] * (1 + 1e-6)
    # every row has the car's damping ratios at its settings
    assert best["damping_ratios"] and all("damping_ratio_low_speed" in m for m in best["damping_ratios"])


def test_the_settings_parameters_reach_the_model(quick_knee4):
    front = _knee_map([600.0, 1500.0], [300.0, 900.0])
    res = click_search(quick_knee4, {"front": front}, exhaustive_limit=10)
    row = next(r for r in res.ranked if r["front"] == {"bump_click": 1, "rebound_click": 0})
    assert row["params"]["c1f"] == 1500.0 and row["params"]["c2f"] == 300.0 and row["params"]["vtf"] == 0.05
    assert row["objective"] == pytest.approx(quick_knee4.objective_value(row["params"]), rel=1e-12)
    # a motion ratio moves the damper's curve to the wheel: c by MR^2, the knee by 1/MR
    res2 = click_search(quick_knee4, {"front": front}, motion_ratio=0.8, exhaustive_limit=10)
    row2 = next(r for r in res2.ranked if r["front"] == {"bump_click": 1, "rebound_click": 0})
    assert row2["params"]["c1f"] == pytest.approx(1500.0 * 0.64) and row2["params"]["vtf"] == pytest.approx(0.0625)


def test_a_map_of_another_law_or_axle_is_refused(quick_knee4):
    asym = DamperMap("asymmetric_knee", ("c1_bump", "c2_bump", "vt_bump", "c1_reb", "c2_reb", "vt_reb"),
                     ("N*s/m", "N*s/m", "m/s") * 2, ("click",), ((0.0, 1.0),), (False,),
                     np.ones((2, 6)), np.zeros(2), path="asym.toml")
    with pytest.raises(InputDataError, match="its law is asymmetric_knee, but the front dampers of model "
                                             "'full_car_7dof' are knee"):
        click_search(quick_knee4, {"front": asym})
    with pytest.raises(InputDataError, match="has no damper group 'middle'; its groups: .*front.*rear"):
        click_search(quick_knee4, {"middle": _knee_map([1.0, 2.0], [1.0, 2.0])})


def test_clicks_cli_ranks_and_refuses_a_mismatched_map(capsys, tmp_path):
    import json

    _knee_map([600.0, 1500.0], [300.0, 900.0]).write(tmp_path / "f.toml")
    rc = main(["clicks", "full7_knee4", "--quick", "--no-optimum", "--map", f"front={tmp_path / 'f.toml'}", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = json.loads(out)
    assert len(d["ranked"]) == 4 and {"front", "objective", "loss_pct", "damping_ratios", "locked"} <= set(d["ranked"][0])
    rc = main(["clicks", "full7_knee4", "--quick", "--no-optimum", "--map", f"rear={tmp_path / 'nothere.toml'}"])
    out, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "damper map" in err and "does not exist" in err
    rc = main(["clicks", "full7_knee4", "--quick", "--no-optimum", "--map", "rear"])
    out, err = capsys.readouterr()
    assert rc == 2 and "give AXLE=MAP.toml" in err
    # a map of another law than the problem's: one line, exit 2
    DamperMap("linear", ("c",), ("N*s/m",), ("click",), ((0.0, 1.0),), (False,), np.array([[800.0], [1600.0]]),
              np.zeros(2)).write(tmp_path / "lin.toml")
    rc = main(["clicks", "full7_knee4", "--quick", "--no-optimum", "--map", f"front={tmp_path / 'lin.toml'}"])
    out, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "its law is linear, but the front dampers" in err and out == ""


CLICK_PROBLEM = """
[problem]
name = "knee4_clicks"
model = "full_car_7dof"
options = {{ damper = "knee", inerters = false, tyre_liftoff = true }}

[lap]
source = "quick"

[road]
kind = "iso8608"
class = "B"
seed = 1

[free]
front = {{ kind = "click", map = "f.toml" }}
rear = {{ kind = "click", map = "r.toml", motion_ratio = {mr} }}
{extra}
[solver]
transcription = "single_shooting"
integrator = "radau2"
"""


def test_a_problem_file_poses_the_fit_over_the_clicks(tmp_path, capsys):
    import json

    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    _knee_map([600.0, 1500.0], [300.0, 900.0]).write(tmp_path / "f.toml")
    _knee_map([500.0, 1200.0], [400.0]).write(tmp_path / "r.toml")
    (tmp_path / "p.toml").write_text(CLICK_PROBLEM.format(mr=0.9, extra=""))
    spec = load_problem_spec(tmp_path / "p.toml")
    assert [c[0] for c in spec.clicks] == ["front", "rear"] and spec.free == {}
    problem = build_problem(spec, quick=True)
    assert any(p.endswith("r.toml") for p, _ in problem.spec.digests)  # an edited map is a changed input
    # its free parameters are the mapped laws', bounded by the maps (the rear moved to the wheel)
    bounds = {f.name: (f.lower, f.upper) for f in problem.free}
    assert bounds["c1f"] == (600.0, 1500.0) and bounds["c1r"] == pytest.approx((500.0 * 0.81, 1200.0 * 0.81))
    assert bounds["c2r"] == pytest.approx((400.0 * 0.81, 400.0 * 0.81))  # one rebound click: fixed there
    with pytest.raises(Exception, match="fits the clicks of damper maps"):
        problem.solve()
    res = click_search(problem)
    direct = click_search(problem, {"front": read_map(tmp_path / "f.toml"), "rear": read_map(tmp_path / "r.toml")},
                          motion_ratio={"rear": 0.9})
    assert res.ranked[0]["front"] == direct.ranked[0]["front"] and res.ranked[0]["rear"] == direct.ranked[0]["rear"]
    assert res.ranked[0]["objective"] == pytest.approx(direct.ranked[0]["objective"], rel=1e-12)
    rc = main(["solve", str(tmp_path / "p.toml"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert json.loads(out)["ranked"][0]["front"] == res.ranked[0]["front"]
    # clicks and continuous parameters together are refused in one line
    (tmp_path / "mixed.toml").write_text(CLICK_PROBLEM.format(mr=1.0, extra='bf = { lower = "0 kg", upper = "5 kg" }'))
    rc = main(["solve", str(tmp_path / "mixed.toml")])
    out, err = capsys.readouterr()
    assert rc == 2 and "mixes clicks (front, rear) with continuous parameters (bf)" in err
