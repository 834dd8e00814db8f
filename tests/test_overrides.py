"""--set NAME=VALUE and run --params (#26 item 4): a fixed parameter of the car replaced from the
command line, checked like a parameter file's value, recorded in the result's provenance and
in the journals' keys, and checked again for plausibility."""

from __future__ import annotations

import json
import warnings

import pytest


def _cli(capsys, *argv):
    from damper_casadi.cli import main

    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_solve_with_set_fits_that_car_and_records_it(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("DAMPER_CASADI_PLAUSIBILITY", "warn")
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        rc, out, err = _cli(capsys, "solve", "full7_linear", "--quick", "--set", "Iyy=140 kg*m^2", "--set",
                            "h=0.3 m", "--out", tmp_path)
    assert rc == 0, err
    d = json.loads((tmp_path / "full7_linear.json").read_text())
    assert d["provenance"]["overrides"] == {"Iyy": 140.0, "h": 0.3}
    assert d["fixed"]["Iyy"] == 140.0 and d["fixed"]["h"] == 0.3
    # the car fitted is checked, not the set it came from: a plausible pitch inertia, no warning
    assert "Iyy" not in err
    # the same fit without --set is another car (the set's 720 kg*m^2)
    rc, out, err = _cli(capsys, "solve", "full7_linear", "--quick", "--json")
    base = json.loads(out)
    assert base["fixed"]["Iyy"] == pytest.approx(719.893547, rel=1e-6) and base["objective"] != d["objective"]
    # an implausible value given with --set is reported, naming the variant
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        rc, out, err = _cli(capsys, "solve", "full7_linear", "--quick", "--set", "Iyy=2000 kg*m^2", "--json")
    assert rc == 0 and "'unm_fsae_2007' with Iyy set" in err and "Iyy = 2000 kg*m^2" in err


@pytest.mark.parametrize("argv,fragment", [
    (("solve", "full7_linear", "--set", "Iyy=140 kg"), "--set Iyy='140 kg': is a mass; expected an inertia"),
    (("solve", "full7_linear", "--set", "Iyy"), "write NAME=VALUE with a unit"),
    (("solve", "full7_linear", "--set", "Iyy=1 kg*m^2", "--set", "Iyy=2 kg*m^2"), "--set Iyy is given twice"),
    (("solve", "full7_linear", "--set", "Iyx=1 kg*m^2"), "model 'full_car_7dof' (problem 'full7_linear') has no "
                                                         "parameter 'Iyx'"),
    (("solve", "full7_linear", "--set", "cf=1 N*s/m"), "'cf' is a free parameter of problem 'full7_linear'"),
    (("solve", "full7_linear", "--set", "Iyy=-5 kg*m^2"), "Iyy"),
    (("pareto", "full7_linear", "--objectives", "grip,comfort", "--set", "kq=1 N/m"), "has no parameter 'kq'"),
    (("run", "--quick", "--set", "Zzz=1 kg"), "--set Zzz: no stage's model has such a parameter"),
    (("run", "--quick", "--set", "c1f=1 N*s/m"), "'c1f' is a free parameter of problem 'full7_knee6'"),
    (("run", "--quick", "--params", "nonesuch"), "unknown parameter set 'nonesuch'"),
])
def test_bad_sets_exit_2_in_one_line(capsys, argv, fragment):
    rc, out, err = _cli(capsys, *argv)
    assert rc == 2 and out == "" and err.count("\n") == 1 and fragment in err, err


def test_run_applies_a_set_to_the_stages_whose_model_has_it(tmp_path):
    from damper_casadi.pipeline import STAGES, stage_variants

    v = stage_variants(STAGES, sets={"Iyy": "140 kg*m^2", "Ixx": "50 kg*m^2"})
    assert "tire_objective" not in v
    for stage, spec in v.items():
        if spec.model == "roll_2dof":  # a roll model: no pitch inertia
            assert spec.overrides == {"Ixx": 50.0}
        elif spec.model == "full_car_7dof":
            assert spec.overrides == {"Iyy": 140.0, "Ixx": 50.0} and spec.fixed["Iyy"] == 140.0
    # --params: every stage's set (a parameter file based on the bundled one)
    p = tmp_path / "car.toml"
    p.write_text('[set]\nname = "car"\nbase = "unm_fsae_2007"\n\n[full_car_7dof]\nIyy = "140 kg*m^2"\n')
    v = stage_variants(STAGES, params=p)
    assert {spec.params for spec in v.values()} == {str(p)}


def test_a_set_is_part_of_a_fronts_and_a_sweeps_definition(tmp_path):
    import dataclasses

    from damper_casadi.studies.design_sweep import definition_hash, load_sweep
    from damper_casadi.studies.pareto import ParetoSpec

    a = ParetoSpec("full7_linear", ("load_transfer", "comfort"), points=3, quick=True)
    b = ParetoSpec("full7_linear", ("load_transfer", "comfort"), points=3, quick=True, overrides=(("Iyy", 140.0),))
    assert a.definition_hash() != b.definition_hash()
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nname = "s"\nproblem = "full7_linear"\nduration = "1 s"\n[grid]\nkf = ["20 kN/m", "30 kN/m"]\n')
    s = load_sweep(f)
    assert definition_hash(s) != definition_hash(dataclasses.replace(s, overrides=(("Iyy", 140.0),)))


def test_a_sweep_refuses_a_set_of_what_it_varies(capsys, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nname = "s"\nproblem = "full7_linear"\nduration = "1 s"\n[grid]\nkf = ["20 kN/m", "30 kN/m"]\n')
    rc, out, err = _cli(capsys, "sweep", f, "--set", "kf=25 kN/m", "--out", tmp_path / "o")
    assert rc == 2 and "--set kf: the sweep" in err and "varies it" in err and not (tmp_path / "o").exists()
