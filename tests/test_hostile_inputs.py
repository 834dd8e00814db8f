"""#25's remaining reproducers: each gives a one-line error or the right number, never a wrong
number under exit 0 nor a traceback."""

import json
import re
import textwrap

import numpy as np
import pytest

from damper_casadi import DamperCasadiError
from damper_casadi.catalog import Model
from damper_casadi.cli import main
from damper_casadi.symbolic import (
    Body,
    Coordinate,
    Damper,
    Gravity,
    Input,
    LinearDamperLaw,
    Spring,
    Topology,
    Tyre,
    symbols,
)


def _quarter(name="q"):
    ms, mu, k, kt, c, g = symbols("ms mu k kt c g")
    zs, zu = Coordinate("zs", role="heave"), Coordinate("zu", role="wheel")
    road = Input("y", "m", "road height under the tyre")
    return Topology(name, coordinates=(zs, zu), inputs=(road,),
                    bodies=(Body("sprung", ms, zs), Body("unsprung", mu, zu)),
                    elements=(Spring("spring", zs, zu, k), Damper("damper", zs, zu, LinearDamperLaw(c)),
                              Tyre("tyre", zu, road.symbol, kt)), gravity=Gravity(g))


VALUES = {"ms": 250.0, "mu": 35.0, "k": 40e3, "kt": 150e3, "c": 2000.0, "g": 9.80665}


def test_a_negative_stiffness_is_an_unstable_mode_not_a_zero_frequency():
    m = Model.from_topology(_quarter(), {**VALUES, "k": -2e5})
    res = m.modes()
    assert len(res.unstable) == 1
    bad = res.unstable[0]
    assert np.isnan(bad.omega) and bad.omega_sq < 0 and "diverges" in bad.label
    assert "nan" in res.format_table()


def test_modes_of_a_statically_unstable_model_file_exit_1(tmp_path, capsys):
    f = _model_file(tmp_path, HEADER.replace('ParamSpec("k", "stiffness", "spring")',
                                             'ParamSpec("k", "stiffness", "spring", "any")'), name="neg.py")
    p = tmp_path / "neg.toml"
    p.write_text('[set]\nname = "neg"\n[bad]\nm = "10 kg"\nk = "-1 kN/m"\ng = "9.81 m/s^2"\n')
    code = main(["modes", str(f), "--params", str(p)])
    err = capsys.readouterr().err
    assert code == 1 and "statically unstable" in err and "negative stiffness" in err


def _model_file(tmp_path, body: str, name="bad.py", extra: str = ""):
    f = tmp_path / name
    f.write_text(textwrap.dedent(body) + extra)
    return f


HEADER = '''
    from damper_casadi.params import ParamSpec
    from damper_casadi.symbolic import Body, Coordinate, Gravity, Spring, Topology, symbols
    NAME = "bad"
    PARAMETERS = {"m": ParamSpec("m", "mass", "mass"), "k": ParamSpec("k", "stiffness", "spring"),
                  "g": ParamSpec("g", "acceleration", "g")}
    def build():
        m, k, g = symbols("m k g")
        z = Coordinate("z", role="heave")
        return Topology(NAME, coordinates=(z,), bodies=(Body("b", m, z),),
                        elements=(Spring("s", z, 0, k),), gravity=Gravity(g))
'''


def test_required_parameters_naming_an_unknown_parameter_is_one_line(tmp_path, capsys):
    f = _model_file(tmp_path, HEADER, extra="\ndef required_parameters():\n    return ['m', 'k', 'g', 'zeta']\n")
    p = tmp_path / "p.toml"
    p.write_text('[set]\nname = "p"\n[bad]\nm = "10 kg"\nk = "1 kN/m"\ng = "9.81 m/s^2"\n')
    assert main(["modes", str(f), "--params", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert "required_parameters() names zeta" in err and len(err.splitlines()) == 1


def test_a_parameter_named_like_a_coordinate_is_refused(tmp_path, capsys):
    body = HEADER.replace('"g": ParamSpec("g", "acceleration", "g")}',
                          '"g": ParamSpec("g", "acceleration", "g"), "z": ParamSpec("z", "length", "offset")}')
    f = _model_file(tmp_path, body)
    p = tmp_path / "p.toml"
    p.write_text('[set]\nname = "p"\n[bad]\nm = "10 kg"\nk = "1 kN/m"\ng = "9.81 m/s^2"\nz = "1 m"\n')
    assert main(["modes", str(f), "--params", str(p)]) == 2
    err = capsys.readouterr().err
    assert "PARAMETERS names z (a coordinate)" in err


def test_option_given_twice_is_refused(capsys):
    assert main(["modes", "quarter_car_2dof", "--option", "damper=knee", "--option", "damper=linear"]) == 2
    assert "--option damper is given twice" in capsys.readouterr().err


def test_multi_knee_knees_out_of_order_are_refused(tmp_path):
    from damper_casadi.errors import ParameterError

    p = tmp_path / "p.toml"
    p.write_text('[set]\nname = "p"\nbase = "unm_fsae_2007"\n[quarter_car_2dof]\nvk_1 = "0.2 m/s"\nvk_2 = "0.05 m/s"\n')
    with pytest.raises(ParameterError, match="knees out of order"):
        Model.load("quarter_car_2dof", params=p, damper="multi_knee")


def _fit(tmp_path, extra: str, options='{ damper = "linear", inerters = false }', free='cf = { lower = "100 N*s/m", '
         'upper = "3000 N*s/m" }'):
    f = tmp_path / "prob.toml"
    f.write_text(f'[problem]\nname = "p"\nmodel = "full_car_7dof"\noptions = {options}\n[lap]\nsource = "quick"\n'
                 f'dt = "0.005 s"\n[road]\nkind = "none"\n[free]\n{free}\n{extra}')
    return f


def test_c2_le_c1_on_a_linear_damper_is_refused(tmp_path):
    from damper_casadi.fit.problem_file import load_problem

    f = _fit(tmp_path, "[constraints]\nc2_le_c1 = true\n")
    with pytest.raises(DamperCasadiError, match="c2_le_c1 = true, but no damper law"):
        load_problem(f)


def test_a_start_of_1e_30_moves():
    """Variables are scaled by their start; a start of 1e-30 would never move (its scale is
    at least 1e-6 of the bounds' size now)."""
    import dataclasses

    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    spec = load_problem_spec("half4_linear")
    prob = build_problem(spec, quick=True)
    f0 = prob.free[0]
    free = (dataclasses.replace(f0, lower=0.0, initial=1e-30),) + tuple(prob.free[1:])
    prob = dataclasses.replace(prob, free=free)
    tr = prob.transcribe()
    assert tr.scale[0] >= 1e-6 * f0.upper
    res = prob.solve()
    assert res.params[f0.name] > 1.0, res.params


def test_quick_keeps_the_problems_step(tmp_path):
    from damper_casadi.fit.problem_file import make_lap

    assert make_lap("default", 0.0025, quick=True).dt == pytest.approx(0.0025)
    assert make_lap("default", 0.005, quick=True).duration <= 1.0 + 1e-9


def test_a_re_export_into_another_models_folder_leaves_none_of_its_files(tmp_path):
    from damper_casadi.codegen.export import export_c

    out = tmp_path / "c"
    a = Model.from_topology(_quarter("car_a"), VALUES)
    b = Model.from_topology(_quarter("car_b"), VALUES)
    export_c(a, out, quick=True)
    assert (out / "libdamper_car_a.so").exists()
    export_c(b, out, quick=True)
    names = {p.name for p in out.iterdir()}
    assert not any("car_a" in n for n in names), names
    assert json.loads((out / "manifest.json").read_text())["model"] == "car_b"


@pytest.mark.parametrize("name, why", [("_x", "ASCII identifier starting with a letter"),
                                       ("\u00f1ame", "ASCII identifier"), ("set", "[set] table")])
def test_model_names_that_would_break_files_or_c_are_refused(tmp_path, capsys, name, why):
    f = _model_file(tmp_path, HEADER.replace('NAME = "bad"', f'NAME = {name!r}'), name="m.py")
    assert main(["models", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert why in err and len(err.splitlines()) == 1


def test_an_element_name_with_a_hyphen_is_refused_by_name(tmp_path, capsys):
    f = _model_file(tmp_path, HEADER.replace('Spring("s", z, 0, k)', 'Spring("my-spring", z, 0, k)'))
    p = tmp_path / "p.toml"
    p.write_text('[set]\nname = "p"\n[bad]\nm = "10 kg"\nk = "1 kN/m"\ng = "9.81 m/s^2"\n')
    assert main(["modes", str(f), "--params", str(p)]) == 2
    assert "element name 'my-spring' is not allowed" in capsys.readouterr().err


def test_a_print_in_a_model_file_does_not_break_json_and_sys_exit_is_an_error(tmp_path, capsys):
    f = _model_file(tmp_path, HEADER, extra="\nprint('hello from the model file')\n")
    p = tmp_path / "p.toml"
    p.write_text('[set]\nname = "p"\n[bad]\nm = "10 kg"\nk = "1 kN/m"\ng = "9.81 m/s^2"\n')
    assert main(["modes", str(f), "--params", str(p), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["model"] == "bad" and "hello" in cap.err
    g = _model_file(tmp_path, HEADER, name="exits.py", extra="\nimport sys\nsys.exit(3)\n")
    assert main(["modes", str(g), "--params", str(p)]) == 2
    assert "called sys.exit(3)" in capsys.readouterr().err


@pytest.mark.parametrize("change, why", [(("PDY1 = 1.5", "PDY1 = -1.5"), "must be positive"),
                                         (("PDY2 = -0.1", "PDY2 = -0.1\nPDY1 = 1.2"), "PDY1 is given twice"),
                                         (("LMUY = 1", "LMUY = 0"), "LMUY = 0 must be a positive")])
def test_a_tir_with_a_negative_friction_or_a_duplicated_key_is_refused(tmp_path, change, why):
    from fixtures_data import TIR

    from damper_casadi.errors import InputDataError
    from damper_casadi.inputs.tir import read_tir

    f = tmp_path / "t.tir"
    f.write_text(TIR.replace(*change))
    with pytest.raises(InputDataError, match=why):
        read_tir(f)
    f.write_text(TIR)
    assert read_tir(f)["PDY1"] == 1.5


@pytest.mark.parametrize("mapping, why", [({"y": "lap.ay"}, "that signal is in m/s^2, the input is in m"),
                                          ({"y": "lap.speed"}, "that signal is in m/s, the input is in m")])
def test_an_input_map_refuses_a_signal_of_another_dimension(mapping, why):
    from damper_casadi.errors import InputDataError
    from damper_casadi.inputs.inputmap import resolve_sources
    from damper_casadi.symbolic import Input

    with pytest.raises(InputDataError, match=re.escape(why)):
        resolve_sources([Input("y", "m", "road height")], mapping)
    with pytest.raises(InputDataError, match="that signal is in m, the input is in m/s\\^2"):
        resolve_sources([Input("ay", "m/s^2", "lateral acceleration")], {"ay": "road.lf"})
    assert resolve_sources([Input("y", "m", "road height")], {"y": "road.rf"})["y"].key == "rf"


def test_a_dyno_table_of_a_fit_that_did_not_converge_is_refused(tmp_path, capsys):
    from damper_casadi.studies.topology_search import searches_dir

    prob = searches_dir() / "_quarter_comfort_lap.toml"
    assert main(["solve", str(prob), "--quick", "--out", str(tmp_path), "--json"]) == 0
    f = tmp_path / "quarter_strut_comfort.json"
    d = json.loads(f.read_text())
    assert main(["damper-table", str(f), "--json"]) == 0
    capsys.readouterr()
    d["success"], d["status"] = False, "Maximum_Iterations_Exceeded"
    g = tmp_path / "failed.json"
    g.write_text(json.dumps(d))
    assert main(["damper-table", str(g)]) == 2
    assert "did not converge" in capsys.readouterr().err


def test_a_dyno_table_of_merged_corners_is_drawn(tmp_path, capsys):
    # the half car's side damper is both corners of its axle (2 c): its record says so and the
    # table is drawn from it (it was refused as "an expression of parameters")
    assert main(["solve", "half4_linear", "--quick", "--out", str(tmp_path), "--json"]) == 0
    c = json.loads(capsys.readouterr().out)["params"]["c"]
    assert main(["damper-table", str(tmp_path / "half4_linear.json"), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert table["columns"][2] == "damper_l [N]"
    row = next(r for r in table["rows"] if r[0] == pytest.approx(0.254))
    assert row[2] == pytest.approx(2 * c * 0.254, rel=1e-9)


def test_workers_and_starts_below_one_are_refused_before_anything_runs(capsys):
    assert main(["solve", "half4_linear", "--quick", "--starts", "2", "--workers", "0"]) == 2
    assert capsys.readouterr().err.strip() == "damper-casadi: error: --workers must be at least 1, got 0"
    assert main(["solve", "half4_linear", "--quick", "--starts", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "damper-casadi: error: --starts must be at least 1, got 0"  # nothing announced first


def test_names_too_long_for_a_file_name_are_refused_up_front(tmp_path, capsys):
    from damper_casadi.fit.problem_file import load_problem_spec

    p = tmp_path / "long.toml"
    p.write_text('[problem]\nname = "' + "p" * 300 + '"\nmodel = "half_car_4dof"\nparams = "unm_fsae_2007"\n'
                 '[free]\nc = { lower = "100 N*s/m", upper = "5000 N*s/m" }\n')
    with pytest.raises(DamperCasadiError, match="at most 64 characters"):  # it wrote nothing after the solve
        load_problem_spec(p)
    f = _model_file(tmp_path, HEADER.replace('NAME = "bad"', f'NAME = {"m" * 65!r}'), name="long.py")
    assert main(["models", str(f)]) == 2
    assert "at most 64 characters" in capsys.readouterr().err


def test_a_tiny_frequency_is_printed_with_its_digits_not_as_zero(tmp_path, capsys):
    f = _model_file(tmp_path, HEADER, name="heavy.py")
    p = tmp_path / "heavy.toml"
    p.write_text('[set]\nname = "heavy"\n[bad]\nm = "1e30 kg"\nk = "1 kN/m"\ng = "9.81 m/s^2"\n')
    assert main(["modes", str(f), "--params", str(p)]) == 0
    out = capsys.readouterr().out
    assert "3.162e-14" in out and "5.033e-15" in out  # sqrt(1e3 / 1e30) rad/s, / 2 pi Hz
