"""damper-casadi lap from-track / import / show."""

import json

import pytest

from damper_casadi.cli import main

KEYS = {"duration_s", "lap_time_s", "max_ay_g", "max_ax_g", "min_ax_g", "distance_m", "samples", "dt_s"}


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_from_track_json_out_and_plot(capsys, tmp_path):
    out, png = tmp_path / "lap.csv", tmp_path / "lap.png"
    rc, stdout, _ = run(capsys, "lap", "from-track", "FSG", "--laps", "2", "--out", out, "--plot", png, "--json")
    assert rc == 0
    data = json.loads(stdout)
    assert KEYS <= set(data)
    assert data["lap_time_s"] == pytest.approx(data["duration_s"] / 2, abs=0.01)
    assert data["max_ay_g"] == pytest.approx(1.5, abs=1e-3)
    assert out.exists() and png.exists() and png.stat().st_size > 10_000
    rc, stdout, _ = run(capsys, "lap", "show", out, "--json")
    again = json.loads(stdout)
    assert again["samples"] == data["samples"] and again["lap_time_s"] == pytest.approx(data["lap_time_s"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lap.csv", "lap.png"]  # no temporary files left


def test_from_track_default_is_about_80_s(capsys):
    rc, stdout, _ = run(capsys, "lap", "from-track", "FSG", "--dt", "0.01", "--json")
    data = json.loads(stdout)
    assert 65 <= data["duration_s"] <= 95 and data["laps"] >= 3


def test_from_track_grip_option_changes_the_lap(capsys):
    rc, stdout, _ = run(capsys, "lap", "from-track", "skidpad", "--ay-max", "1.2", "--json")
    assert json.loads(stdout)["max_ay_g"] == pytest.approx(1.2, abs=1e-3)


def test_import_openlap_preset(capsys, tmp_path, opentrack_log):
    out = tmp_path / "hillclimb.csv"
    rc, stdout, _ = run(capsys, "lap", "import", opentrack_log.path, "--preset", "openlap", "--out", out, "--json")
    assert rc == 0
    data = json.loads(stdout)
    assert KEYS <= set(data)
    assert data["samples"] == opentrack_log.samples and data["distance_m"] == pytest.approx(opentrack_log.distance_m)
    assert data["ay_vs_speed_x_yaw_rate"]["correlation"] > 0.99
    rc, stdout, _ = run(capsys, "lap", "show", out)
    assert "Synthetic Hillclimb" in stdout and "km/h" in stdout


def test_import_with_a_map(capsys, tmp_path):
    log = tmp_path / "log.csv"
    log.write_text("Time,Lat,Speed\n0,0.5,36\n0.1,0.6,45\n0.2,0.7,54\n")
    rc, stdout, _ = run(capsys, "lap", "import", log, "--map", "time=Time:s,ay=Lat:g,speed=Speed:km/h", "--json")
    assert rc == 0 and json.loads(stdout)["samples"] == 3


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["lap", "from-track", "Monza"], "track 'Monza' is neither a bundled map"),
        (["lap", "from-track", "FSG", "--laps", "0"], "laps = 0 must be a positive integer"),
        (["lap", "from-track", "FSG", "--power", "-5"], "car limit power_w"),
        (["lap", "import", "x.csv"], "give --preset openlap or --map"),
        (["lap", "import", "x.csv", "--preset", "openlap"], "log file 'x.csv' does not exist"),
        (["lap", "show", "x.csv"], "lap file 'x.csv' does not exist"),
        (["lap", "from-track", "FSG", "--dt=0"], "dt = 0.0 must be a positive number of seconds"),
        (["lap", "from-track", "FSG", "--dt=-1"], "dt = -1.0 must be a positive number of seconds"),
        (["lap", "from-track", "FSG", "--dt=nan"], "dt = nan must be a positive number of seconds"),
    ],
)
def test_bad_input_exit_2(capsys, argv, fragment):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == "" and fragment in err and err.count("\n") == 1


def test_bad_output_path_writes_nothing(capsys, tmp_path):
    rc, out, err = run(capsys, "lap", "from-track", "FSG", "--laps", "1", "--out", tmp_path / "no" / "lap.csv")
    assert rc == 2 and "does not exist" in err
    assert list(tmp_path.iterdir()) == []


def test_lap_csv_with_a_bom_and_with_a_duplicated_column(capsys, tmp_path):
    bom = tmp_path / "bom.csv"
    bom.write_bytes("\ufefftime [s],ay [m/s^2],ax [m/s^2],az [m/s^2],speed [m/s]\n0,0,0,0,10\n0.1,1,0,0,10\n"
                    .encode("utf-8"))
    rc, out, _ = run(capsys, "lap", "show", bom, "--json")
    assert rc == 0 and json.loads(out)["samples"] == 2
    dup = tmp_path / "dup.csv"
    dup.write_text("time [s],ay [m/s^2],ay [g],ax [m/s^2],az [m/s^2],speed [m/s]\n0,0,5,0,0,10\n0.1,1,5,0,0,10\n")
    rc, out, err = run(capsys, "lap", "show", dup)
    assert rc == 2 and "column 'ay' appears twice (columns 2 and 3)" in err and err.count("\n") == 1
