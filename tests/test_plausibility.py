"""Is this a car? The bundled set's pitch inertia is reported as implausible, a plausible set is
not, and the command line says so in one line."""

import warnings

import pytest


@pytest.fixture(autouse=True)
def _checks_on(monkeypatch):
    monkeypatch.setenv("DAMPER_CASADI_PLAUSIBILITY", "warn")  # conftest turns them off elsewhere

from damper_casadi import Model
from damper_casadi.plausibility import PlausibilityWarning, implausible


def _findings(**load):
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        Model.load("full_car_7dof", **load)
    return [str(w.message) for w in got if issubclass(w.category, PlausibilityWarning)]


def test_the_bundled_sets_pitch_inertia_is_implausible():
    found = _findings()
    assert len(found) == 1
    assert "Iyy = 719.9 kg*m^2" in found[0] and "dynamic index Iyy/(Mb*Lf*Lr) of 5.29" in found[0]
    assert "radius of gyration of 1.75 m on a 1.52 m wheelbase" in found[0]


def test_a_plausible_set_gives_no_warning(tmp_path):
    p = tmp_path / "car.toml"
    p.write_text('[set]\nname = "car"\nbase = "unm_fsae_2007"\n\n[full_car_7dof]\nIyy = "140 kg*m^2"\n')
    assert _findings(params=str(p)) == []


def test_the_closed_forms():
    car = {"Mb": 235.0, "Lf": 0.794, "Lr": 0.730, "Iyy": 235.0 * 0.794 * 0.730, "Ixx": 60.0, "tf": 1.27, "tr": 1.22}
    assert implausible(car) == []  # dynamic index exactly 1, roll radius of gyration 0.41 track widths
    assert len(implausible({**car, "Iyy": 3 * car["Iyy"]})) == 1
    assert "roll radius of gyration" in implausible({**car, "Ixx": 600.0})[0]
    assert implausible({"Mb": 1.0}) == []  # a model without those parameters: nothing to check


def test_the_raw_thesis_set_is_not_checked():
    assert _findings(params="thesis") == []


def test_the_check_can_be_turned_off(monkeypatch):
    monkeypatch.setenv("DAMPER_CASADI_PLAUSIBILITY", "off")
    assert _findings() == []


def test_the_command_line_warns_in_one_line(capsys):
    from damper_casadi.cli import main

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert main(["modes", "full_car_7dof", "--json"]) == 0
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.startswith("damper-casadi: warning:")]
    assert lines and "dynamic index" in lines[0]
    assert "PlausibilityWarning" not in err
