"""ISO 2631-1 frequency weightings: the standard's factors, and the weighted RMS of a car (#38)."""

import numpy as np
import pytest

from damper_casadi.analysis.iso2631 import (
    vdv,
    weighted_signal,
    weighting_factor,
    weighting_polynomials,
    weighting_state_space,
)
from damper_casadi.analysis.random_road import rms_response, road_intensity
from damper_casadi.catalog import Model
from damper_casadi.cli import main
from damper_casadi.errors import AnalysisError

#: ISO 2631-1:1997 Table 3: the third-octave band centres [Hz] and the weighting factors x 1000
THIRD_OCTAVES = [0.1, 0.125, 0.16, 0.2, 0.25, 0.315, 0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0,
                 5.0, 6.3, 8.0, 10.0, 12.5, 16.0, 20.0, 25.0, 31.5, 40.0, 50.0, 63.0, 80.0]
WK = [31.2, 48.6, 79.0, 121, 182, 263, 352, 418, 459, 477, 482, 484, 494, 531, 631, 804, 967, 1039, 1054, 1036,
      988, 902, 768, 636, 513, 405, 314, 246, 186, 132]
WD = [62.4, 97.3, 158, 243, 365, 530, 713, 853, 944, 992, 1011, 1008, 968, 890, 776, 642, 512, 409, 323, 253,
      202, 161, 125, 100, 80.0, 63.2, 49.4, 38.8, 29.5, 21.1]


@pytest.mark.parametrize("name,table", [("wk", WK), ("wd", WD)])
def test_the_weightings_are_the_standards_table(name, table):
    got = weighting_factor(name, np.array(THIRD_OCTAVES))
    np.testing.assert_allclose(got, np.array(table) / 1000, rtol=0.01)


@pytest.mark.parametrize("name", ["wk", "wd"])
def test_the_filter_realises_the_weighting(name):
    A, B, C, D = weighting_state_space(name)
    assert D.item() == 0.0 and np.all(np.linalg.eigvals(A).real < 0)
    f = np.logspace(-1, 2, 13)
    H = [(C @ np.linalg.solve(2j * np.pi * x * np.eye(A.shape[0]) - A, B)).item() for x in f]
    np.testing.assert_allclose(np.abs(H), weighting_factor(name, f), rtol=1e-9)
    num, den = weighting_polynomials(name)
    assert len(den) - 1 == A.shape[0]  # a sine through the filter settles to the weighting's gain
    t = np.arange(0, 20, 1e-3)
    y = weighted_signal(name, t, np.sin(2 * np.pi * 5.0 * t))
    assert np.max(np.abs(y[t > 15])) == pytest.approx(weighting_factor(name, 5.0), rel=2e-3)


@pytest.mark.parametrize("name", ["wk", "wd"])
def test_the_filter_is_scipys_realisation_and_first_order_hold(name):
    """The hand-written controllable canonical form and first-order hold (a fit no longer
    imports scipy.signal, a second of every process) are scipy.signal's tf2ss and
    lsim(interp=True), on a random signal over a lap's length."""
    import scipy.signal

    from damper_casadi.analysis.iso2631 import _tf2ss, weighting_sections

    for num, den in weighting_sections(name):
        for own, ref in zip(_tf2ss(num, den), scipy.signal.tf2ss(num, den)):
            np.testing.assert_allclose(own, np.atleast_2d(ref), rtol=1e-14, atol=1e-14 * np.abs(ref).max())
    t = np.arange(14200) * 0.005
    a = np.random.default_rng(1).normal(size=t.size)
    _, ref, _ = scipy.signal.lsim(weighting_state_space(name), a, t, interp=True)
    got = weighted_signal(name, t, a)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11 * np.abs(ref).max())
    with pytest.raises(ValueError, match="evenly"):
        weighted_signal(name, np.array([0.0, 0.1, 0.3]), np.zeros(3))


def test_the_weighted_rms_of_a_quarter_car_is_the_integral_of_its_weighted_response():
    """a_w^2 = (1/pi) int_0^inf |H(jw) W(jw)|^2 S dw for white road velocity of intensity S: the
    Lyapunov equation with the filter's states appended against a direct integration."""
    model = Model.load("quarter_car_2dof")
    S = road_intensity("B", 20.0)
    res = rms_response(model, S, speed=20.0, road_class="B", weighting="wk")
    name = next(k for k in res.rms if k.endswith("[Wk]"))
    row = list(res.rms).index(name.replace(" [Wk]", ""))
    c, A, G = res.C[row], res.A, res.G
    w = np.logspace(-3, 4, 200_001)
    H = np.array([c @ np.linalg.solve(1j * x * np.eye(A.shape[0]) - A, G[:, 0]) for x in w[::100]])
    Hw = np.interp(w, w[::100], np.abs(H) ** 2) * weighting_factor("wk", w / (2 * np.pi)) ** 2
    direct = np.sqrt(np.trapezoid(Hw, w) * S / np.pi)
    assert res.rms[name] == pytest.approx(direct, rel=1e-3)
    assert res.rms[name] < res.rms[name.replace(" [Wk]", "")]  # Wk is below 1 at the body's 1-2 Hz


def test_vdv_of_a_sine_is_its_closed_form():
    """VDV of a sine of amplitude a over T: (3 a^4 T / 8)^(1/4)."""
    t = np.linspace(0, 10, 100_001)
    assert vdv(t, 2.0 * np.sin(2 * np.pi * 3 * t)) == pytest.approx((3 * 16 * 10 / 8) ** 0.25, rel=1e-6)


def test_an_unknown_weighting_is_one_line_and_exit_2(capsys):
    with pytest.raises(AnalysisError, match=r"unknown frequency weighting 'wx'; allowed: wk, wd, none"):
        rms_response(Model.load("quarter_car_2dof"), 1e-4, weighting="wx")
    rc = main(["rms", "quarter_car_2dof", "--weighting", "wx"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and "unknown frequency weighting 'wx'" in err and err.count("\n") == 1


def test_rms_weighting_on_the_command_line(capsys):
    rc = main(["rms", "quarter_car_2dof", "--weighting", "wk"])
    out, _ = capsys.readouterr()
    assert rc == 0 and "[Wk]" in out and "ISO 2631-1 Wk (vertical, seated)" in out


def test_the_weighted_comfort_screens_value_and_gradient():
    """The topology search's comfort screen with Wk: its value is rms_response's weighted RMS of
    the same body acceleration, its exact gradient the central difference."""
    from damper_casadi.studies.search_file import load_search
    from damper_casadi.studies.search_screen import Screen, candidate_model

    spec = load_search("smith_wang_quarter")
    cand = next(c for c in spec.candidates() if c.label == "(b|c)-k1")
    model, _ = candidate_model(spec, cand)
    bounds = spec.free_of(cand, model)
    sc = Screen(model, "comfort", "B", 25.0, list(bounds), weighting="wk")
    plain = Screen(model, "comfort", "B", 25.0, list(bounds))
    v = {"b": 40.0, "c": 1500.0, "k1": 8e4}
    J, g = sc.evaluate(v)
    assert J < plain.evaluate(v, False)[0]  # Wk < 1 below 4 Hz, where the body's acceleration is
    from conftest import assert_screen_gradient

    assert_screen_gradient(sc, v, J, g)


def test_a_search_files_weighting_is_checked(tmp_path):
    from damper_casadi.studies.search_file import SearchError, load_search

    here = __import__("pathlib").Path(__file__).resolve().parents[1] / "problems" / "searches"
    src = (here / "smith_wang_quarter.toml").read_text().replace("_quarter_comfort_lap.toml",
                                                                  str(here / "_quarter_comfort_lap.toml"))
    assert "[screen]" in src
    f = tmp_path / "s.toml"
    f.write_text(src.replace("[screen]", "[screen]\nweighting = \"wk\"", 1))
    spec = load_search(f)
    assert spec.weighting == "wk" and spec.measure_label.endswith("ISO 2631-1 Wk-weighted")
    f.write_text(src.replace("[screen]", "[screen]\nweighting = \"wz\"", 1))
    with pytest.raises(SearchError, match=r"\[screen\] weighting: unknown frequency weighting 'wz'"):
        load_search(f)
