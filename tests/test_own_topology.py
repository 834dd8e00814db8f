"""A topology that is not bundled, end to end through the documented doors: a model file, a
parameter file and a problem file used by the CLI (modes, solve, export-c, sweep), and
``Model.from_topology`` in Python; roles from kinds; clear errors for every bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from damper_casadi.cli import main

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def readme_file(name: str) -> str:
    """The contents of a file the README's "Your own topology" section shows."""
    m = re.search(r"File `" + re.escape(name) + r"`:\n\n```\w+\n(.*?)\n```", README, re.S)
    assert m, f"README shows no file {name}"
    return m.group(1) + "\n"


#: the README's example: a quarter car whose damper and inerter sit in series with a spring
#: (Smith & Wang's layout S); the node between them has inertance only
MODEL, PARAMS, PROBLEM, SWEEP = (readme_file(n) for n in ("my_quarter.py", "my_quarter.toml",
                                                            "my_quarter_fit.toml", "sweep_ks.toml"))

VALUES = {"ms": 56.0, "mu": 14.0, "k": 20e3, "ks": 60e3, "d": 1500.0, "b": 20.0, "kt": 96e3, "g": 9.80665}


def hand_frequencies(v=VALUES):
    """From T = ms zs'^2/2 + mu zu'^2/2 + b (zn' - zu')^2/2 and
    V = k (zs - zu)^2/2 + ks (zs - zn)^2/2 + kt zu^2/2 (+ gravity, which only shifts q0)."""
    ms, mu, k, ks, b, kt = (v[n] for n in ("ms", "mu", "k", "ks", "b", "kt"))
    M = np.array([[ms, 0, 0], [0, b, -b], [0, -b, mu + b]])
    K = np.array([[k + ks, -ks, -k], [-ks, ks, 0], [-k, 0, k + kt]])
    return np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True))


@pytest.fixture
def files(tmp_path):
    d = tmp_path / "car"
    d.mkdir()
    for name, text in (("my_quarter.py", MODEL), ("my_quarter.toml", PARAMS), ("my_quarter_fit.toml", PROBLEM),
                       ("sweep_ks.toml", SWEEP)):
        (d / name).write_text(text)
    return d


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_modes_of_a_model_file_equal_the_hand_derivation(files, capsys):
    rc, out, err = run(capsys, "modes", files / "my_quarter.py", "--params", files / "my_quarter.toml", "--json")
    assert rc == 0, err
    data = json.loads(out)
    assert data["coordinates"] == ["zs", "zn", "zu"]
    omega = sorted(m["omega_rad_s"] for m in data["modes"])
    np.testing.assert_allclose(omega, hand_frequencies(), rtol=1e-9)


def test_solve_export_and_sweep_through_the_cli(files, capsys, tmp_path):
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    prob_file = files / "my_quarter_fit.toml"
    rc, out, err = run(capsys, "solve", prob_file, "--quick", "--json", "--out", tmp_path / "res")
    assert rc == 0, err
    res = json.loads(out)
    assert res["status"] == "Solve_Succeeded" and res["model"] == "my_quarter"
    assert res["objective_label"] == "||body_acc||" and res["objective_unit"] == "m/s^2"
    assert res["kinds"] == {"d": "damping"}
    assert res["params_display"]["d"]["unit"] == "lbf*s/in"
    d_opt = res["params"]["d"]
    assert 100 < d_opt < 5000  # interior
    assert res["objective"] < res["initial_objective"]
    # a local minimum: small perturbations do not lower the objective
    prob = build_problem(load_problem_spec(prob_file), quick=True)
    best = prob.objective({"d": d_opt})
    assert best == pytest.approx(res["objective"], rel=1e-12)
    for f in (0.99, 1.01):
        assert prob.objective({"d": d_opt * f}) >= best * (1 - 1e-12)

    rc, out, err = run(capsys, "export-c", files / "my_quarter.py", "--problem", prob_file, "--quick",
                       "--out", tmp_path / "c", "--check", "--json")
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["model"] == "my_quarter"
    assert all(v["pass"] for v in summary["check"].values()), summary["check"]
    assert set(summary["functions"]) >= {f"damper_my_quarter_{f}" for f in
                                         ("rhs", "rk4_step", "simulate", "objective", "objective_gradient")}
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    units = {p["name"]: p["unit"] for p in manifest["parameter_order"]}
    assert units["d"] == "N*s/m" and units["b"] == "kg"

    rc, out, err = run(capsys, "sweep", files / "sweep_ks.toml", "--out", tmp_path / "sw", "--serial", "--json")
    assert rc == 0, err
    sw = json.loads(out)
    assert sw["succeeded"] == 2 and sw["objective_label"] == "||body_acc|| [m/s^2]"
    optima = [r["d [N*s/m]"] for r in sw["rows"]]
    assert optima[0] != pytest.approx(optima[1], rel=1e-3)  # the series spring changes the optimum


def test_models_lists_problems_and_shows_a_model_file(files, capsys):
    rc, out, _ = run(capsys, "models", "--json")
    data = json.loads(out)
    assert {p["name"] for p in data["problems"]} >= {"full7_knee4", "roll2_linear"}
    assert all({"model", "free", "description"} <= set(p) for p in data["problems"])
    rc, out, _ = run(capsys, "models", files / "my_quarter.py", "--json")
    info = json.loads(out)
    assert info["name"] == "my_quarter" and info["options"] == {"layout": "series"}
    kinds = {p["name"]: (p["kind"], p["unit"]) for p in info["parameters"]}
    assert kinds["d"] == ("damping", "N*s/m") and kinds["b"] == ("inertance", "kg")
    assert "body_acc" in info["outputs"]
    rc, out, _ = run(capsys, "models", files / "my_quarter.py")
    assert rc == 0 and "d              damping" in out


def test_from_topology_fit_and_export(tmp_path):
    """A topology built in Python goes straight into modes, a fit and export_c."""
    import importlib.util

    from damper_casadi.catalog import Model
    from damper_casadi.codegen.export import export_c
    from damper_casadi.fit.problem import FitProblem, FreeParameter
    from damper_casadi.fit.problem_file import make_lap, make_roads

    (tmp_path / "mq.py").write_text(MODEL)
    spec = importlib.util.spec_from_file_location("mq_test_module", tmp_path / "mq.py")
    mq = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mq)
    values = dict(VALUES, ms="56 kg", k="20 kN/m")  # numbers are SI, strings carry units
    m = Model.from_topology(mq.build(), values)
    assert m.values["k"] == 20e3 and m.kind("d") == "damping" and m.kind("b") == "inertance"
    np.testing.assert_allclose(sorted(x.omega for x in m.modes().modes), hand_frequencies(), rtol=1e-9)
    lap = make_lap("default", 0.005, quick=True)
    roads = make_roads({}, lap, m, {"road": "road.left"})
    prob = FitProblem("py_fit", m, (FreeParameter("d", 100, 5000),), lap, roads, inputs={"road": "road.left"},
                      objective_output="body_acc", transcription="single_shooting")
    r = prob.solve()
    assert r.success and 100 < r.params["d"] < 5000
    s = export_c(m, tmp_path / "c", problem=prob, check=True)
    assert all(v["pass"] for v in s["check"].values())
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert [p["name"] for p in manifest["parameter_order"]] == list(m.dynamics.param_names)
    assert {p["name"]: p["kind"] for p in manifest["parameter_order"]}["d"] == "damping"
    assert manifest["model_source"] == "Model.from_topology"
    # without a problem, the example's lap needs the input map
    s2 = export_c(m, tmp_path / "c2", inputs={"road": "road.lf"}, quick=True)
    assert s2["model"] == "my_quarter"
    from damper_casadi import DamperCasadiError

    with pytest.raises(DamperCasadiError, match="input .road."):
        export_c(m, tmp_path / "c3", quick=True)
    assert not (tmp_path / "c3").exists()


def test_a_damping_not_named_c_is_bounded_by_the_step_check(files):
    from damper_casadi import DamperCasadiError
    from damper_casadi.catalog import Model
    from damper_casadi.fit.problem import FitProblem, FreeParameter
    from damper_casadi.fit.problem_file import make_lap, make_roads

    m = Model.load(files / "my_quarter.py", params=files / "my_quarter.toml")
    assert m.kind("d") == "damping"
    lap = make_lap("default", 0.005, quick=True)
    roads = make_roads({}, lap, m, {"road": "road.lf"})
    kw = dict(lap=lap, roads=roads, inputs={"road": "road.lf"}, objective_output="body_acc")
    FitProblem("ok", m, (FreeParameter("d", 100, 5000),), **kw)
    # 200 kN*s/m on a 20 kg node: |lambda| ~ d/b = 1e4 1/s, far past RK4 at 5 ms
    with pytest.raises(DamperCasadiError, match=r"at the upper damping bounds the fastest mode"):
        FitProblem("stiff", m, (FreeParameter("d", 100, 200e3),), **kw).checked()


def test_no_role_is_read_from_a_name_prefix():
    root = Path(__file__).resolve().parent.parent
    pat = re.compile(r"""startswith\(\s*["'](c|b|vt|c1|c2|k|m)["']""")
    hits = [f"{p.relative_to(root)}:{i + 1}" for p in [*root.joinpath("damper_casadi").rglob("*.py"),
                                                       *root.joinpath("models").rglob("*.py")]
            for i, line in enumerate(p.read_text().splitlines()) if pat.search(line)]
    assert not hits, hits


def test_knee_ordering_comes_from_the_law():
    from damper_casadi.symbolic import Body, Coordinate, Damper, KneeDamperLaw, LinearDamperLaw, Spring, symbols
    from damper_casadi.symbolic.topology import Topology

    lo, hi, v, c, m, k = symbols("low_slope high_slope knee lin mass stiff")
    z = Coordinate("z")
    top = Topology("t", (z,), bodies=(Body("m", m, z),),
                   elements=(Spring("s", z, 0, k), Damper("d1", z, 0, KneeDamperLaw(2 * lo, 2 * hi, v)),
                             Damper("d2", z, 0, LinearDamperLaw(c))))
    assert top.parameter_roles() == {"low_slope": "damping", "high_slope": "damping", "knee": "velocity",
                                     "lin": "damping", "stiff": "stiffness", "mass": "mass"}
    assert top.ordered_parameter_pairs() == (("high_slope", "low_slope"),)


# --- bad input: one line, exit 2, nothing written ----------------------------------------


BAD_MODELS = {
    "missing.py": None,
    "syntax.py": "NAME = 'x'\ndef build(:\n",
    "no_build.py": "NAME = 'x'\nPARAMETERS = {}\n",
    "no_params.py": "NAME = 'x'\ndef build():\n    return None\n",
    "raises.py": "NAME = 'x'\nPARAMETERS = {}\ndef build():\n    raise RuntimeError('the factory is broken')\n",
    "not_topology.py": "NAME = 'x'\nPARAMETERS = {}\ndef build():\n    return 42\n",
    "bad_name.py": "NAME = 'my-car'\nPARAMETERS = {}\ndef build():\n    return 42\n",
    "bundled_name.py": "NAME = 'full_car_7dof'\nPARAMETERS = {}\ndef build():\n    return 42\n",
}
FRAGMENTS = {
    "missing.py": "does not exist",
    "syntax.py": "has a syntax error at line 2",
    "no_build.py": "does not define build",
    "no_params.py": "does not define PARAMETERS",
    "raises.py": "build() raised RuntimeError: the factory is broken",
    "not_topology.py": "build() returned int, not a damper_casadi.symbolic.Topology",
    "bad_name.py": "must be an ASCII identifier starting with a letter",
    "bundled_name.py": "is a bundled model's name",
}


@pytest.mark.parametrize("name", list(BAD_MODELS))
@pytest.mark.parametrize("command", ["modes", "export-c", "models"])
def test_bad_model_files(tmp_path, capsys, name, command):
    f = tmp_path / name
    if BAD_MODELS[name] is not None:
        f.write_text(BAD_MODELS[name])
    argv = [command, f] + (["--out", tmp_path / "out"] if command == "export-c" else [])
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert FRAGMENTS[name] in err and str(f) in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "edit,fragment",
    [
        (("my_quarter.toml", "[my_quarter]", "[other]"), "unknown table [other]"),
        (("my_quarter.toml", "base_model = \"quarter_car_2dof\"\n", ""),  # the set then has no g
         "is missing 1 value(s): g"),
        (("my_quarter_fit.toml", 'road = "road.lf"', 'road = "road.middle"'), "unknown road 'middle'"),
        (("my_quarter_fit.toml", 'road = "road.lf"', 'road = "lap.yaw"'), "unknown lap channel 'yaw'"),
        (("my_quarter_fit.toml", 'road = "road.lf"', 'rood = "road.lf"'), "has no input(s) rood"),
        (("my_quarter_fit.toml", 'road = "road.lf"', 'road = "3 kg"'), "the input is in m"),
        (("my_quarter_fit.toml", 'output = "body_acc"', 'output = "comfort"'), "needs output(s) comfort, which model 'my_quarter' does not have"),
        (("my_quarter_fit.toml", 'model = "my_quarter.py"', 'model = "nope.py"'), "nope.py' does not exist"),
    ],
)
def test_bad_parameter_and_problem_files(files, tmp_path, capsys, edit, fragment):
    fname, old, new = edit
    p = files / fname
    p.write_text(p.read_text().replace(old, new))
    out_dir = tmp_path / "res"
    rc, out, err = run(capsys, "solve", files / "my_quarter_fit.toml", "--quick", "--out", out_dir)
    assert rc == 2 and err.count("\n") == 1, err
    assert fragment in err
    assert not out_dir.exists()


def test_a_parameter_file_without_the_models_table(files, capsys):
    (files / "empty.toml").write_text('[set]\nname = "empty"\n')
    rc, out, err = run(capsys, "modes", files / "my_quarter.py", "--params", files / "empty.toml")
    assert rc == 2 and "no [my_quarter] table" in err and err.count("\n") == 1


def test_a_massless_node_is_named_with_the_parameter_that_made_it(files, capsys):
    p = files / "my_quarter.toml"
    p.write_text(p.read_text().replace('b = "20 kg"', 'b = "0 kg"'))
    rc, out, err = run(capsys, "modes", files / "my_quarter.py", "--params", p)
    assert rc == 2 and err.count("\n") == 1
    assert "coordinate 'zn' has no mass and no inertance with b = 0" in err
    assert "bound its inertance above 0" in err
