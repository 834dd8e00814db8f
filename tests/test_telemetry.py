"""Logged telemetry: an OpenTRACK export (generated, with known truth), column maps, units
and bad input."""

import numpy as np
import pytest

from damper_casadi import InputDataError
from damper_casadi.inputs.lap import G0
from damper_casadi.inputs.telemetry import import_log, parse_column_map


@pytest.fixture(scope="module")
def portaria(opentrack_log):
    return import_log(opentrack_log.path, preset="openlap")


@pytest.fixture
def PORTARIA(opentrack_log):
    return opentrack_log.path


def test_opentrack_export_imports_with_one_line_preset(portaria, opentrack_log):
    truth = opentrack_log
    lap = portaria.lap
    assert lap.n == truth.samples
    assert lap.summary()["distance_m"] == pytest.approx(truth.distance_m)
    assert lap.name == "Synthetic Hillclimb"
    # no time column: the rate that makes distance equal the integral of speed recovers the
    # true 10 Hz (to the 1 m resolution of the Distance column), not the header's 20 Hz
    assert 1 / lap.dt == pytest.approx(truth.true_rate_hz, rel=1e-3)
    assert np.trapezoid(lap.speed, lap.t) == pytest.approx(truth.distance_m, rel=1e-9)
    assert any("Export Frequency of 20 Hz does not" in d for d in portaria.derived)
    assert any("ax from the derivative of speed" in d for d in portaria.derived)
    # km/h -> m/s, G -> m/s^2
    np.testing.assert_allclose(lap.speed, truth.speed, atol=0.01 / 3.6)
    np.testing.assert_allclose(lap.ay, truth.ay, atol=1e-5 * G0)
    # ax from the smoothed derivative of speed follows the true acceleration
    ax_true = np.interp(lap.t, truth.t, truth.ax)
    assert np.max(np.abs(lap.ax - ax_true)) < 0.03 * G0
    s = lap.summary()
    assert s["max_ax_g"] == pytest.approx(truth.ax.max() / G0, abs=0.01)
    assert s["min_ax_g"] == pytest.approx(truth.ax.min() / G0, abs=0.01)


def test_opentrack_ay_agrees_with_speed_times_yaw_rate(portaria, opentrack_log):
    lap = portaria.lap
    m = lap.speed > 5.0
    vr = lap.speed[m] * portaria.yaw_rate[m]
    ay = lap.ay[m]
    assert np.corrcoef(vr, ay)[0, 1] > 0.99
    # deg/s -> rad/s and G -> m/s^2 agree to within the accelerometer's noise
    assert np.sqrt(np.mean((vr - ay) ** 2)) / G0 < 1.2 * opentrack_log.ay_noise_g
    slope = np.polyfit(vr, ay, 1)[0]
    assert slope == pytest.approx(1.0, abs=0.1)


def test_lowpass_and_scaling(portaria, PORTARIA):
    lp = import_log(PORTARIA, preset="openlap", lowpass_hz=1.0, scale_to_g=1.5)
    assert np.max(np.abs(lp.lap.ay)) / G0 == pytest.approx(1.5, rel=1e-12)
    # a 1 Hz low-pass removes the high-frequency content
    hf = lambda x: np.std(np.diff(x, 2))  # noqa: E731
    peak = np.max(np.abs(portaria.lap.ay)) / G0
    assert hf(lp.lap.ay) < 0.8 * hf(portaria.lap.ay) * (1.5 / peak)
    r = import_log(PORTARIA, preset="openlap", dt=0.01)
    assert r.lap.dt == pytest.approx(0.01)


def _write(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_generic_map_with_time_and_units(tmp_path):
    p = _write(tmp_path, "Time,LatAcc,LongAcc,Speed\n0,0.5,0.1,36\n0.1,0.6,0.2,45\n0.2,0.7,0.0,54\n")
    cols = parse_column_map("time=Time:s,ay=LatAcc:g,ax=LongAcc:g,speed=Speed:km/h")
    lap = import_log(p, columns=cols).lap
    np.testing.assert_allclose(lap.ay, np.array([0.5, 0.6, 0.7]) * G0)
    np.testing.assert_allclose(lap.speed, [10, 12.5, 15])
    np.testing.assert_allclose(lap.az, 0)


def test_units_row_and_mph(tmp_path):
    p = _write(tmp_path, "t,lat,v\ns,m/s^2,mph\n0,1,10\n1,2,20\n2,3,30\n")
    lap = import_log(p, columns={"time": ("t", None), "ay": ("lat", None), "speed": ("v", None)}).lap
    np.testing.assert_allclose(lap.speed, np.array([10, 20, 30]) * 0.44704)


def test_distance_sampled_log_becomes_time_based(tmp_path):
    s = np.arange(0, 101, 1.0)  # every metre
    v = np.full(s.size, 20.0)
    rows = "\n".join(f"{a},{b},0.1" for a, b in zip(s, v))
    p = _write(tmp_path, "Dist,Speed,Lat\nm,m/s,g\n" + rows + "\n")
    r = import_log(p, columns={"distance": ("Dist", None), "speed": ("Speed", None), "ay": ("Lat", None)})
    assert r.lap.duration == pytest.approx(5.0, rel=1e-9)
    assert any("distance-sampled" in d for d in r.derived)


@pytest.mark.parametrize(
    "text,spec,fragment",
    [
        ("Time,Lat,Speed\n0,1,1\n1,1,1\n", "time=Time:s,ay=LatAcc:g,speed=Speed:m/s",
         "missing column(s) 'LatAcc'; columns found: 'Time', 'Lat', 'Speed'"),
        ("Time,Lat,Speed\n0,1,1\n1,nan,1\n", "time=Time:s,ay=Lat:g,speed=Speed:m/s",
         "column 'Lat' row 3: value is nan (not finite)"),
        ("Time,Lat,Speed\n0,1,1\n1,oops,1\n", "time=Time:s,ay=Lat:g,speed=Speed:m/s",
         "column 'Lat' row 3: 'oops' is not a number"),
        ("Time,Lat,Speed\n0,1,1\n1,1,1\n0.5,1,1\n", "time=Time:s,ay=Lat:g,speed=Speed:m/s",
         "column 'Time' row 4: not monotonic (1 then 0.5; it must increase)"),
        ("Dist,Lat,Speed\n0,1,1\n2,1,1\n1,1,1\n", "distance=Dist:m,ay=Lat:g,speed=Speed:m/s",
         "column 'Dist' row 4: not monotonic (2 then 1; it must not decrease)"),
        ("Time,Lat,Speed\n0,1,1\n1,1,1\n", "time=Time:s,ay=Lat:km/h,speed=Speed:m/s",
         "column 'Lat' (ay): unit 'km/h' is not a unit of acceleration"),
        ("Time,Lat,Speed\n0,1,1\n1,1,1\n", "time=Time:s,ay=Lat:g,speed=Speed:blorps",
         "column 'Speed' (speed): unknown unit 'blorps'"),
        ("Time,Lat,Speed\n0,1,1\n1,1,1\n", "time=Time:kg,ay=Lat:g,speed=Speed:m/s",
         "unit 'kg' is not a unit of time"),
        ("Time,Lat,Speed\n0,1,1\n1,1,-1\n", "time=Time:s,ay=Lat:g,speed=Speed:m/s",
         "column 'Speed' row 3: speed is negative"),
    ],
)
def test_bad_logs_name_file_column_and_row(tmp_path, text, spec, fragment):
    p = _write(tmp_path, text)
    with pytest.raises(InputDataError) as err:
        import_log(p, columns=parse_column_map(spec))
    assert fragment in str(err.value)
    assert str(p) in str(err.value)


def test_bad_maps_and_presets(tmp_path, PORTARIA):
    with pytest.raises(InputDataError, match="unknown channel 'lat'"):
        parse_column_map("lat=Lat:g")
    with pytest.raises(InputDataError, match="expected CHANNEL=COLUMN"):
        parse_column_map("Lat")
    with pytest.raises(InputDataError, match="unknown log preset 'motec'; presets: openlap"):
        import_log(PORTARIA, preset="motec")
    p = _write(tmp_path, "Time,Lat\n0,1\n1,1\n")
    with pytest.raises(InputDataError, match="has no 'speed' channel"):
        import_log(p, columns=parse_column_map("time=Time:s,ay=Lat:g"))
    with pytest.raises(InputDataError, match="does not exist"):
        import_log(tmp_path / "none.csv", preset="openlap")
    with pytest.raises(InputDataError, match="low-pass cutoff 100 Hz must lie between 0 and"):
        import_log(PORTARIA, preset="openlap", lowpass_hz=100)


def test_the_files_units_row_wins_over_a_preset(tmp_path, opentrack_log):
    """An OpenTRACK export whose Distance column is in m (not the preset's km) and speeds in m/s."""
    text = opentrack_log.path.read_text().splitlines()
    head = next(i for i, line in enumerate(text) if line.startswith("Distance,"))
    assert text[head + 1].startswith("km,km/h")
    rows = [line.split(",") for line in text[head + 3:]]
    conv = [",".join([f"{float(r[0]) * 1000:.0f}", f"{float(r[1]) / 3.6:.4f}", *r[2:]]) for r in rows]
    p = tmp_path / "m.csv"
    p.write_text("\n".join(text[:head + 1] + ["m,m/s,deg/s,G,m,deg,,", text[head + 2]] + conv) + "\n")
    ref = import_log(opentrack_log.path, preset="openlap")
    got = import_log(p, preset="openlap")
    assert got.lap.summary()["distance_m"] == pytest.approx(ref.lap.summary()["distance_m"], rel=1e-9)
    assert got.lap.duration == pytest.approx(ref.lap.duration, rel=1e-3)
    np.testing.assert_allclose(got.lap.speed, ref.lap.speed, atol=1e-3)
    assert any("as its units row says" in d for d in got.derived)
    with pytest.raises(InputDataError, match=r"is in 'm' by the file's units row, but the column map says 'km'"):
        import_log(p, preset="openlap", columns={"distance": ("Distance", "km")})
