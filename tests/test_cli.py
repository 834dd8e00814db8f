"""The damper-casadi command line: output, JSON shape, one-line errors with exit status 2."""

import json
import shutil
import subprocess
import sys

import pytest

from damper_casadi.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_models_lists_models_and_sets(capsys):
    rc, out, _ = run(capsys, "models")
    assert rc == 0
    for name in ("quarter_car_2dof", "roll_2dof", "half_car_4dof", "full_car_7dof", "thesis", "unm_fsae_2007"):
        assert name in out
    rc, out, _ = run(capsys, "models", "--json")
    data = json.loads(out)
    assert [m["name"] for m in data["models"]] == ["quarter_car_2dof", "roll_2dof", "half_car_4dof", "full_car_7dof",
                                                   "quarter_car_strut"]
    assert data["default_parameter_set"] == "unm_fsae_2007"
    assert data["models"][3]["coordinates"] == ["zlf", "zlr", "zrr", "zrf", "Z", "roll", "pitch"]
    assert [s["name"] for s in data["searches"]] == ["full7_grip_struts", "smith_wang_quarter"]


def test_modes_json_is_sorted_and_complete(capsys):
    rc, out, _ = run(capsys, "modes", "full_car_7dof", "--json")
    assert rc == 0
    data = json.loads(out)
    assert data["model"] == "full_car_7dof" and data["params"] == "unm_fsae_2007"
    modes = data["modes"]
    assert len(modes) == 7
    omegas = [m["omega_rad_s"] for m in modes]
    assert omegas == sorted(omegas)
    for m in modes:
        assert set(m) >= {"omega_rad_s", "freq_hz", "shape", "label"}
        assert list(m["shape"]) == ["zlf", "zlr", "zrr", "zrf", "Z", "roll", "pitch"]
        assert max(abs(v) for v in m["shape"].values()) == pytest.approx(1.0)
        assert m["freq_hz"] == pytest.approx(m["omega_rad_s"] / (2 * 3.141592653589793))


def test_modes_thesis_table(capsys):
    rc, out, _ = run(capsys, "modes", "full_car_7dof", "--params", "thesis")
    assert rc == 0
    for w in ("0.3892", "1.1091", "4.9396", "24.6694", "24.7129", "26.9172", "26.9862"):
        assert w in out
    assert "not physical" in out


def test_modes_with_option(capsys):
    rc, out, _ = run(capsys, "modes", "quarter_car_2dof", "--option", "inerters=true", "--json")
    assert rc == 0 and json.loads(out)["options"] == {"inerters": True}


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["modes", "full_car"], "unknown model 'full_car'; bundled models: quarter_car_2dof"),
        (["modes", "full_car_7dof", "--params", "fsae"], "unknown parameter set 'fsae'"),
        (["modes", "full_car_7dof", "--params", "missing.toml"], "parameter file 'missing.toml' does not exist"),
        (["modes", "quarter_car_2dof", "--option", "damper=sharp"], "damper='sharp' is not a damper law"),
        (["modes", "quarter_car_2dof", "--option", "inerters=maybe"], "must be true or false"),
        (["modes", "quarter_car_2dof", "--option", "inerters"], "expected KEY=VALUE"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, fragment):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert out == ""
    assert fragment in err
    assert err.count("\n") == 1 and err.startswith("damper-casadi: error: ")


def test_bad_parameter_file_names_file_and_key(capsys, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[set]\nbase = "unm_fsae_2007"\n[full_car_7dof]\nkf = "148 lbf"\n')
    rc, _, err = run(capsys, "modes", "full_car_7dof", "--params", str(f))
    assert rc == 2
    assert str(f) in err and "kf = '148 lbf'" in err and "expected a stiffness" in err


def test_console_script_is_installed():
    exe = shutil.which("damper-casadi") or str(__import__("pathlib").Path(sys.executable).parent / "damper-casadi")
    r = subprocess.run([exe, "modes", "full_car_7dof"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "heave" in r.stdout and "front wheel hop" in r.stdout
    r = subprocess.run([exe, "modes", "nope"], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown model 'nope'" in r.stderr
    r = subprocess.run([exe, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "modes" in r.stdout


def test_json_output_is_always_valid_json():
    """NaN and infinities (a lap's missing metadata, a failed row) print as null, never as NaN."""
    import json as _json

    import numpy as np

    from damper_casadi.cli import _json_text

    text = _json_text({"a": float("nan"), "b": [np.inf, 1.5, np.float64(2.0)], "c": np.array([np.nan, 3.0]),
                       "d": {"e": -np.inf}})
    assert "NaN" not in text and "Infinity" not in text
    assert _json.loads(text) == {"a": None, "b": [None, 1.5, 2.0], "c": [None, 3.0], "d": {"e": None}}
