"""Lap validation, CSV round trip with a units header, resampling, atomic output."""

import numpy as np
import pytest

from damper_casadi import InputDataError
from damper_casadi.inputs import Lap, load_track, simulate_lap
from damper_casadi.inputs.lap import G0


@pytest.fixture(scope="module")
def fsg():
    return simulate_lap(load_track("FSG"), laps=2, dt=0.01).lap


def test_csv_round_trip_is_exact(fsg, tmp_path):
    p = fsg.to_csv(tmp_path / "lap.csv")
    back = Lap.from_csv(p)
    for f in ("t", "ay", "ax", "az", "speed", "distance", "curvature", "x", "y"):
        np.testing.assert_array_equal(getattr(back, f), getattr(fsg, f))
    assert back.name == fsg.name and back.lap_time == fsg.lap_time
    head = p.read_text().splitlines()
    assert head[0] == "# damper_casadi lap v1"
    columns = next(line for line in head if not line.startswith("#"))  # after the metadata lines
    assert columns.startswith("time [s],ay [m/s^2],ax [m/s^2],az [m/s^2],speed [m/s]")
    assert back.meta.get("track_length_m") == fsg.meta.get("track_length_m")


def test_header_units_are_converted(tmp_path):
    p = tmp_path / "g.csv"
    p.write_text("time [ms],ay [g],ax [g],az [m/s^2],speed [km/h]\n0,1,0,0,36\n10,1.5,-0.5,0,72\n20,0,0,0,36\n")
    lap = Lap.from_csv(p)
    np.testing.assert_allclose(lap.t, [0, 0.01, 0.02])
    np.testing.assert_allclose(lap.ay, [G0, 1.5 * G0, 0])
    np.testing.assert_allclose(lap.speed, [10, 20, 10])


@pytest.mark.parametrize(
    "text,fragment",
    [
        ("time [s],ay [g],ax [g],speed [m/s]\n0,0,0,1\n1,0,0,1\n", "missing column(s) az"),
        ("time [s],ay [g],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,x,0,0,1\n", "column 'ay' row 3: 'x' is not a number"),
        ("time [s],ay [g],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,nan,0,0,1\n", "column 'ay' row 3: 'nan' is not finite"),
        ("time [s],ay [g],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,0,0,0,1\n0.5,0,0,0,1\n", "column 'time' row 4: time does not increase"),
        ("time [s],ay [km/h],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,0,0,0,1\n", "column 'ay': unit 'km/h' is not a unit of acceleration"),
        ("time [s],ay [g],ax [g],az [g],speed [blorps]\n0,0,0,0,1\n1,0,0,0,1\n", "column 'speed': unknown unit 'blorps'"),
        ("time [s],ay [g],ax [g],az [g],speed [furlongs]\n0,0,0,0,1\n1,0,0,0,1\n", "unit 'furlongs' is not a unit of speed"),
        ("time [s],ay [g],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,0,0,0,-1\n", "speed is negative at sample 1"),
        ("time [s],ay [g],ax [g],az [g],speed [m/s]\n0,0,0,0,1\n1,0,0,0,1\n3,0,0,0,1\n", "not on a uniform grid"),
    ],
)
def test_bad_lap_files_name_file_column_and_row(tmp_path, text, fragment):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputDataError) as err:
        Lap.from_csv(p)
    assert fragment in str(err.value)
    assert str(p) in str(err.value)


def test_missing_lap_file():
    with pytest.raises(InputDataError, match="lap file 'nope.csv' does not exist"):
        Lap.from_csv("nope.csv")


def test_resample_and_window(fsg):
    r = fsg.resample(0.002)
    assert r.dt == pytest.approx(0.002)
    np.testing.assert_allclose(np.interp(fsg.t, r.t, r.ay), fsg.ay, atol=1e-9)
    w = fsg.window(5.0, 10.0)
    assert w.t[0] == 0 and w.duration == pytest.approx(5.0)
    with pytest.raises(InputDataError, match="dt must be positive"):
        fsg.resample(0)


def test_moments_are_the_thesis_inputs(fsg):
    m = fsg.moments(mass=295.0, cg_height=0.3048)
    np.testing.assert_allclose(m["roll_moment"], 295.0 * 0.3048 * fsg.ay)
    np.testing.assert_allclose(m["pitch_moment"], 295.0 * 0.3048 * fsg.ax)


def test_output_to_a_directory_leaves_nothing(fsg, tmp_path):
    d = tmp_path / "adir"
    d.mkdir()
    with pytest.raises(InputDataError, match="is a directory"):
        fsg.to_csv(d)
    with pytest.raises(InputDataError, match="does not exist"):
        fsg.to_csv(tmp_path / "missing" / "lap.csv")
    assert list(d.iterdir()) == []
    assert [p.name for p in tmp_path.iterdir()] == ["adir"]


def test_invalid_laps_are_refused():
    t = np.arange(5) * 0.1
    z = np.zeros(5)
    with pytest.raises(InputDataError, match="channel 'ay' has 4 samples, time has 5"):
        Lap(t, z[:4], z, z, z + 1)
    with pytest.raises(InputDataError, match="channel 'ax' is not finite at sample 2"):
        Lap(t, z, np.array([0, 0, np.nan, 0, 0]), z, z + 1)
