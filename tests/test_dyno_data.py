"""Dyno data in (#37 items 1-2): the readers, the least-squares fit of a law to every setting, the
damper map, and one clear error for each bad input."""

import json
import math

import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.dyno.damper_map import map_from_fits, read_map
from damper_casadi.dyno.data import read_dyno
from damper_casadi.dyno.example import BUNDLED, CLICKS, NOISE_LBF, example_csv, true_parameters
from damper_casadi.dyno.lawfit import fit_law, fit_settings, law_functions
from damper_casadi.errors import InputDataError

IN, LBF = 0.0254, 4.4482216152605


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _force(law, params, v):
    names, _, f, _ = law_functions(law)
    return np.asarray(f(v, [params[n] for n in names]), dtype=float) * np.ones_like(v)


def test_bundled_example_is_its_generators_output():
    assert BUNDLED.read_text(encoding="utf-8") == example_csv()


def test_bundled_example_reads_as_a_5x5_grid_in_si_rebound_positive():
    d = read_dyno(BUNDLED)
    assert d.layout == "peaks" and d.setting_names == ("bump_click", "rebound_click")
    assert d.axes == (tuple(map(float, CLICKS)),) * 2 and d.continuous == (False, False)
    s = d.settings[0]
    assert s.velocity.size == 16
    # in the file bump is positive, in in/s and lbf; inside, rebound is positive, SI
    bump = s.velocity < 0
    assert np.allclose(np.sort(-s.velocity[bump]), np.array([0.5, 1, 2, 3, 5, 8, 10, 15]) * IN)
    assert np.all(s.force[bump] < 0) and np.all(s.force[~bump] > 0)


@pytest.mark.parametrize("law, truth", [
    ("knee", {"c1": 4200.0, "c2": 900.0, "vt": 0.06}),
    ("asymmetric_knee", {"c1_bump": 3000.0, "c2_bump": 700.0, "vt_bump": 0.05,
                         "c1_reb": 5200.0, "c2_reb": 1300.0, "vt_reb": 0.08}),
])
def test_a_law_is_fitted_back_within_the_noise(law, truth):
    """Points drawn from known parameters with Gaussian noise: the residual RMS is the noise's,
    and the parameters come back within a few of their standard errors (a few per cent)."""
    rng = np.random.default_rng(7)
    sigma = 4.0  # N
    speeds = np.geomspace(0.005, 0.5, 25)
    v = np.concatenate([-speeds, speeds])
    F = _force(law, truth, v) + rng.normal(0, sigma, v.size)
    fit = fit_law(law, v, F)
    assert 0.7 * sigma < fit.rms_N < 1.3 * sigma
    # each parameter's standard error from the Jacobian at the truth: cov = sigma^2 (J'J)^-1
    names, _, _, jac = law_functions(law)
    J = np.column_stack([np.asarray(c, dtype=float) * np.ones_like(v) for c in jac(v, [truth[n] for n in names])])
    se = sigma * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    for k, e in zip(names, se):
        assert abs(fit.values[k] - truth[k]) < 4 * e, (k, fit.values[k], truth[k], e)
        assert e < 0.1 * truth[k]  # and the data fix each parameter (the test is not vacuous)
    assert abs(fit.worst["residual_N"]) == pytest.approx(np.max(np.abs(fit.force(v) - F)))


def test_every_setting_of_the_example_fits_the_asymmetric_knee_to_its_noise():
    d = read_dyno(BUNDLED)
    fits = fit_settings(d, "asymmetric_knee")
    sigma = NOISE_LBF * LBF
    # the noise estimated from the residuals of all settings (16 points, 6 parameters each):
    # 250 degrees of freedom, so within 15 % of the noise the data were made with
    dof = sum(f.points - 6 for f in fits)
    pooled = math.sqrt(sum(f.rms_N ** 2 * f.points for f in fits) / dof)
    assert 0.85 * sigma < pooled < 1.15 * sigma
    for s, f in zip(d.settings, fits):
        assert f.rms_N < 2 * sigma, d.label(s.setting)
        # the curve (not each parameter: a knee is weakly fixed by points 0.5 in/s apart) within
        # a few noise widths of the truth over the measured range
        v = np.linspace(-15 * IN, 15 * IN, 61)
        truth = _force("asymmetric_knee", true_parameters(*s.setting), v)
        assert np.max(np.abs(f.force(v) - truth)) < 4 * sigma, d.label(s.setting)
    # the symmetric knee cannot follow a damper whose rebound is stiffer than its bump
    knee = fit_settings(d, "knee")
    assert max(f.rms_N for f in knee) > 10 * sigma


def _loops_csv(path, k_spring=0.0):
    """Sinusoidal strokes at four peak velocities through a knee law (plus a gas spring
    ``k x`` that makes a loop), compression positive, mm and N."""
    law = {"c1": 3000.0, "c2": 800.0, "vt": 0.05}
    lines = ["time [s],position [mm],force [N]"]
    t0 = 0.0
    for amp, freq in ((0.005, 1.0), (0.01, 2.0), (0.0125, 4.0), (0.0125, 6.0)):
        t = np.arange(0, 2 / freq, 1 / (2000 * freq))
        x = amp * np.sin(2 * np.pi * freq * t)  # compression positive
        v = amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t)
        F = -_force("knee", law, -v) + k_spring * x  # bump positive
        lines += [f"{t0 + a:.9f},{b * 1000:.6f},{c:.4f}" for a, b, c in zip(t, x, F)]
        t0 += 2 / freq + 1e-3
    path.write_text("\n".join(lines) + "\n")
    return law


def test_loops_give_each_half_cycles_peak_and_the_hysteresis(tmp_path):
    law = _loops_csv(tmp_path / "loops.csv")
    d = read_dyno(tmp_path / "loops.csv")
    assert d.layout == "loops" and d.setting_names == ()
    s = d.settings[0]
    assert s.velocity.size >= 14  # two cycles of four strokes, each two half cycles
    assert np.allclose(s.force, _force("knee", law, s.velocity), rtol=2e-3, atol=0.5)
    fit = fit_law("knee", s.velocity, s.force)
    for k, x in law.items():
        assert fit.values[k] == pytest.approx(x, rel=0.02)
    assert s.hysteresis_N < 1.0  # no loop without a spring
    # a gas spring k x: at half the peak velocity the two branches stand sqrt(3) A apart in x
    _loops_csv(tmp_path / "gas.csv", k_spring=20000.0)
    g = read_dyno(tmp_path / "gas.csv").settings[0]
    amps = [0.005, 0.01, 0.0125, 0.0125]
    assert g.hysteresis_N == pytest.approx(20000.0 * math.sqrt(3) * np.mean(amps), rel=0.03)


def test_the_map_round_trips_and_interpolates_only_where_the_adjuster_is_continuous(tmp_path):
    d = read_dyno(BUNDLED)
    fits = fit_settings(d, "knee")
    m = map_from_fits(d, fits)
    m.write(tmp_path / "m.toml")
    r = read_map(tmp_path / "m.toml")
    assert r.law == "knee" and r.parameters == ("c1", "c2", "vt") and r.data_sha256 == d.digest
    assert r.values((2, 3)) == pytest.approx(fits[2 * 5 + 3].values)
    assert r.values({"bump_click": 2, "rebound_click": 3}) == r.values((2, 3))
    with pytest.raises(InputDataError, match="lies between clicks; bump_click is a detent adjuster"):
        r.values((2.5, 3))
    with pytest.raises(InputDataError, match="outside the measured 0..4"):
        r.values((5, 3))
    mid = r.values((2.5, 3), relaxed=True)  # the clicks search's relaxation may
    lo, hi = r.values((2, 3)), r.values((3, 3))
    assert min(lo["c1"], hi["c1"]) <= mid["c1"] <= max(lo["c1"], hi["c1"])
    # a needle (a continuous adjuster) interpolates between its measured turns
    text = BUNDLED.read_text().replace("bump_click,rebound_click", "needle_turns,rebound_click")
    (tmp_path / "needle.csv").write_text(text)
    n = read_dyno(tmp_path / "needle.csv")
    assert n.continuous == (True, False)
    nm = map_from_fits(n, fit_settings(n, "linear"))
    c = nm.values((1.5, 2))["c"]
    assert min(nm.values((1, 2))["c"], nm.values((2, 2))["c"]) < c < max(nm.values((1, 2))["c"], nm.values((2, 2))["c"])


def test_dyno_import_cli_prints_every_settings_fit_and_writes_the_map(capsys, tmp_path):
    rc, out, err = run(capsys, "dyno", "import", BUNDLED, "--law", "asymmetric_knee", "--map", tmp_path / "m.toml",
                       "--plot", tmp_path / "fit.png")
    assert rc == 0, err
    assert "25 setting(s) (5 bump_click x 5 rebound_click)" in out and "rms [N]" in out
    assert (tmp_path / "m.toml").exists() and (tmp_path / "fit.png").stat().st_size > 10000
    rc, out, err = run(capsys, "dyno", "import", BUNDLED, "--law", "knee", "--json")
    d = json.loads(out)
    assert rc == 0 and len(d["fits"]) == 25 and set(d["fits"][0]["values"]) == {"c1", "c2", "vt"}
    assert {"rms_N", "worst", "bump_click", "rebound_click"} <= set(d["fits"][0])


def _bad(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


GOOD_ROWS = "".join(f"{b},{r},{v},{v * 30}\n" for b in (0, 1) for r in (0, 1) for v in (-10, -5, -2, 2, 5, 10))


@pytest.mark.parametrize("text, message", [
    ("bump_click,rebound_click,velocity,force [lbf]\n" + GOOD_ROWS, "have no unit in the header"),
    ("bump_click,rebound_click,velocity [in/s],force [lbf]\n" + GOOD_ROWS.replace("2,60", "2,nan", 1),
     "line 5: force = 'nan' is not a finite number"),
    ("bump_click,rebound_click,velocity [in/s],force [lbf]\n" + "".join(
        f"{b},{r},5,150\n" for b in (0, 1) for r in (0, 1)), "has 1 point\\(s\\); a law is fitted to each setting"),
    ("bump_click,rebound_click,velocity [in/s],force [lbf]\n" + "".join(
        line + "\n" for line in GOOD_ROWS.splitlines() if not line.startswith("1,1,")),
     "the settings do not form a grid .* 1 of the 4 combinations have no points \\(bump_click=1, rebound_click=1\\)"),
    ("bump_click,rebound_click,velocity [bananas/s],force [lbf]\n" + GOOD_ROWS, "unknown unit 'bananas/s'"),
    ("bump_click,rebound_click,velocity [in/s],force [in]\n" + GOOD_ROWS, "is not a unit of force"),
])
def test_bad_dyno_files_get_one_line_and_exit_2_and_no_map(capsys, tmp_path, text, message):
    import re

    rc, out, err = run(capsys, "dyno", "import", _bad(tmp_path, text), "--law", "knee", "--map", tmp_path / "m.toml")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("damper-casadi: error: dyno file") and re.search(message, err), err
    assert not (tmp_path / "m.toml").exists()


def test_an_asymmetric_law_needs_both_directions(capsys, tmp_path):
    text = "velocity [in/s],force [lbf]\n" + "".join(f"{v},{v * 30}\n" for v in (1, 2, 3, 5, 8, 10, 12))
    rc, out, err = run(capsys, "dyno", "import", _bad(tmp_path, text), "--law", "asymmetric_knee")
    assert rc == 2 and "no rebound point, and the asymmetric_knee law has rebound parameters" in err
    rc, out, err = run(capsys, "dyno", "import", _bad(tmp_path, text), "--law", "spline")  # 10 parameters
    assert rc == 2 and "7 point(s), and the spline law has 10 parameters" in err


def test_a_map_file_that_is_not_a_grid_or_not_its_laws_is_refused(tmp_path):
    d = read_dyno(BUNDLED)
    m = map_from_fits(d, fit_settings(d, "linear"))
    text = m.to_toml()
    (tmp_path / "law.toml").write_text(text.replace('law = "linear"', 'law = "knee"'))
    with pytest.raises(InputDataError, match=r"parameters = \['c'\]; the knee law's are \['c1', 'c2', 'vt'\]"):
        read_map(tmp_path / "law.toml")
    cut = text[: text.rindex("[[point]]")]
    (tmp_path / "cut.toml").write_text(cut)
    with pytest.raises(InputDataError, match="do not form a grid"):
        read_map(tmp_path / "cut.toml")
