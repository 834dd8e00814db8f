"""ISO 8608 roads: PSD, seeds, coherence, wheelbase delay; the thesis's noise and slalom."""

import numpy as np
import pytest
import scipy.signal

from damper_casadi import InputDataError
from damper_casadi.inputs import load_track, simulate_lap
from damper_casadi.inputs.lap import G0
from damper_casadi.inputs.roads import (
    INCH,
    class_coherence,
    class_gd_n0,
    coherence,
    input_matrix,
    iso8608_profile,
    psd_estimate,
    slalom_lap,
    uniform_noise,
    wheel_roads,
)


def test_class_means():
    assert class_gd_n0("A") == 16e-6
    assert class_gd_n0("c") == 256e-6
    assert class_gd_n0("H") == 262144e-6
    with pytest.raises(InputDataError, match="road class 'Z' is not one of A, B, C, D, E, F, G, H"):
        class_gd_n0("Z")


@pytest.mark.parametrize("road_class", ["A", "C", "E"])
def test_psd_matches_the_class_within_10_percent(road_class):
    band = (0.05, 10.0)
    p = iso8608_profile(5000.0, road_class, seed=11, dx=0.02, band=band)
    f, P = psd_estimate(p.z_left, p.dx, segment=100.0)
    ref = class_gd_n0(road_class) * (np.maximum(f, 1e-12) / 0.1) ** -2
    # third-octave bands across the band used (away from the band edges)
    edges = 0.1 * 2 ** (np.arange(0, 16) / 3)
    edges = edges[edges <= 5.0]
    for lo, hi in zip(edges[:-1], edges[1:]):
        k = (f >= lo) & (f < hi)
        assert k.sum() >= 3
        ratio = P[k].mean() / ref[k].mean()
        assert abs(ratio - 1) < 0.10, (road_class, lo, hi, ratio)


def test_same_seed_same_road():
    a = iso8608_profile(300.0, "C", seed=5, track_width=1.24)
    b = iso8608_profile(300.0, "C", seed=5, track_width=1.24)
    c = iso8608_profile(300.0, "C", seed=6, track_width=1.24)
    np.testing.assert_array_equal(a.z_left, b.z_left)
    np.testing.assert_array_equal(a.z_right, b.z_right)
    assert not np.allclose(a.z_left, c.z_left)


def test_left_right_coherence_follows_the_table():
    B = 1.245
    p = iso8608_profile(20000.0, "C", seed=2, dx=0.05, track_width=B)
    f, C = scipy.signal.coherence(p.z_left, p.z_right, fs=1 / p.dx, nperseg=4000)
    c = class_coherence("C")
    for n in (0.06, 0.1, 0.2):
        i = int(np.argmin(np.abs(f - n)))
        xi = coherence(f[i], B, c["omega_p"], c["p"], c["a"])
        assert C[i] == pytest.approx(xi**2, abs=0.06)
    # uncorrelated without a track width, and for classes F-H
    q = iso8608_profile(2000.0, "G", seed=2, dx=0.05, track_width=B)
    f, C = scipy.signal.coherence(q.z_left, q.z_right, fs=1 / q.dx, nperseg=2000)
    assert np.mean(C[(f > 0.06) & (f < 1)]) < 0.1


def test_rear_wheels_see_the_front_profile_a_wheelbase_later():
    lap = simulate_lap(load_track("FSG"), laps=1, dt=0.005).lap
    p = iso8608_profile(lap.meta["track_length_m"], "B", seed=1, track_width=1.245)
    r = wheel_roads(lap, p, wheelbase=1.524)
    s = lap.travelled
    np.testing.assert_allclose(r["lr"], p.height(s - 1.524, "left"))
    # as a time delay: the rear at t equals the front at t - wheelbase/speed (a road of
    # long waves, so that interpolating the front's time series in time is exact enough)
    smooth = iso8608_profile(lap.meta["track_length_m"], "B", seed=1, band=(0.05, 1.0))
    rs = wheel_roads(lap, smooth, wheelbase=1.524)
    k = np.arange(2000, 3000)
    t_back = np.interp(s[k] - 1.524, s, lap.t)
    np.testing.assert_allclose(rs["lr"][k], np.interp(t_back, lap.t, rs["lf"]), atol=0.01 * np.std(rs["lf"]))
    # a closed track: the road repeats every lap
    assert p.height(10.0) == pytest.approx(p.height(10.0 + p.length))


def test_thesis_uniform_noise():
    lap = slalom_lap(duration=2.0)
    r = uniform_noise(lap, seed=3)
    for c in ("lf", "lr", "rr", "rf"):
        assert np.max(np.abs(r[c])) <= 0.005 * INCH
        assert np.max(np.abs(r[c])) > 0.9 * 0.005 * INCH
    assert not np.allclose(r["lf"], r["rf"])
    np.testing.assert_array_equal(uniform_noise(lap, seed=3)["lf"], r["lf"])


def test_slalom_moment_is_the_thesis_13056_lb_in():
    lap = slalom_lap()
    LB, LBF = 0.45359237, 4.4482216152605
    m, h = 680 * LB, 12 * INCH
    peak = np.max(np.abs(lap.moments(m, h)["roll_moment"]))
    assert peak / (LBF * INCH) == pytest.approx(13056, rel=1e-3)
    assert np.max(np.abs(lap.ay)) == pytest.approx(1.6 * G0, rel=1e-3)
    # 4.33 rad/s
    f = np.fft.rfftfreq(lap.n, lap.dt)
    assert 2 * np.pi * f[np.argmax(np.abs(np.fft.rfft(lap.ay)))] == pytest.approx(4.33, rel=0.02)


def test_input_matrix_in_model_order():
    lap = slalom_lap(duration=1.0)
    r = uniform_noise(lap, seed=0)
    names = ("road_lf", "road_lr", "road_rr", "road_rf", "ay", "ax", "az")
    U = input_matrix(names, lap, r)
    assert U.shape == (lap.n, 7)
    np.testing.assert_array_equal(U[:, 1], r["lr"])
    np.testing.assert_array_equal(U[:, 4], lap.ay)
    with pytest.raises(InputDataError, match="model input 'wind'"):
        input_matrix(("wind",), lap, r)
    with pytest.raises(InputDataError, match="needs a road"):
        input_matrix(("road_lf",), lap, None)
