"""Damper-velocity histograms (#37 item 4) against the closed form of a sinusoid, from a log and
from a fit's laws."""

import math

import numpy as np
import pytest

from damper_casadi.analysis.damper_velocity import from_log, histogram, law_knees
from damper_casadi.cli import main
from damper_casadi.errors import InputDataError

V, K = 0.2, 0.05  # peak velocity and knee [m/s]


def _closed_form():
    """For v = V sin(wt) over whole periods: the time with |v| > K is 1 - (2/pi) asin(K/V),
    half of it in bump and half in rebound."""
    high = 1 - 2 / math.pi * math.asin(K / V)
    return {"bump_high": 50 * high, "rebound_high": 50 * high, "bump_low": 50 * (1 - high),
            "rebound_low": 50 * (1 - high)}


def test_a_sinusoids_regions_are_the_closed_forms():
    t = np.linspace(0, 4, 40001)  # four periods of 1 Hz
    h = histogram(t, {"d": V * np.sin(2 * np.pi * t)}, {"d": {"bump": K, "rebound": K, "source": "given"}})
    for k, x in _closed_form().items():
        assert h.regions["d"][k] == pytest.approx(x, abs=0.02), k
    assert sum(h.percent["d"]) == pytest.approx(100.0)
    assert h.stats["d"]["rms_m_s"] == pytest.approx(V / math.sqrt(2), rel=1e-3)
    assert np.allclose(h.edges, -h.edges[::-1])  # bins symmetric about zero, 5 mm/s wide
    assert np.diff(h.edges) == pytest.approx(0.005)


def test_a_logged_runs_positions_give_the_same_histogram(tmp_path, capsys):
    t = np.linspace(0, 4, 8001)
    A = V / (2 * np.pi)
    x = A * np.cos(2 * np.pi * t)  # compression positive, so v (rebound +) = -dx/dt = V sin
    lines = ["time [ms],damper_lf [mm],damper_rf [in]"]
    lines += [f"{a * 1000:.6f},{b * 1000:.9f},{b / 0.0254:.9f}" for a, b in zip(t, x)]
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    h = from_log(tmp_path / "log.csv", knee=K)
    for d in ("damper_lf", "damper_rf"):
        for k, v in _closed_form().items():
            assert h.regions[d][k] == pytest.approx(v, abs=0.1), (d, k)
    rc = main(["histogram", str(tmp_path / "log.csv"), "--knee", "50 mm/s", "--csv", str(tmp_path / "h.csv"),
               "--plot", str(tmp_path / "h.png")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "damper_lf" in out and "bump HS %" in out and (tmp_path / "h.png").exists()
    rows = (tmp_path / "h.csv").read_text().splitlines()
    assert rows[1] == "v_low [m/s],v_high [m/s],damper_lf [%],damper_rf [%]"
    # a log without units is refused, as a lap is
    (tmp_path / "bare.csv").write_text("time,damper_lf\n0,1\n1,2\n2,3\n")
    with pytest.raises(InputDataError, match="have no unit in the header"):
        from_log(tmp_path / "bare.csv")


def test_each_laws_knees_split_the_speeds():
    import sympy as sp

    from damper_casadi.symbolic.elements import AsymmetricKneeLaw, KneeDamperLaw, LinearDamperLaw, MultiKneeLaw

    c1, c2, vb, vr = sp.symbols("c1 c2 vb vr")
    vals = {"vb": 0.04, "vr": 0.09}
    assert law_knees(AsymmetricKneeLaw(c1, c2, vb, c1, c2, vr), vals)[("bump")] == 0.04
    assert law_knees(AsymmetricKneeLaw(c1, c2, vb, c1, c2, vr), vals)["rebound"] == 0.09
    assert law_knees(KneeDamperLaw(c1, c2, vr), vals)["bump"] == 0.09
    assert law_knees(MultiKneeLaw((c1, c2, c1), (vb, vr)), vals)["rebound"] == 0.04
    assert law_knees(LinearDamperLaw(c1), vals, default=0.03)["bump"] == 0.03


def test_a_result_files_histogram_is_the_one_its_solve_wrote(tmp_path, capsys):
    """``histogram R.json`` simulates the fit's optimum again: the same shares as the
    ``<name>_damper_velocity.csv`` that ``solve --out`` wrote beside it, and it names the fit."""
    assert main(["solve", "roll2_linear", "--quick", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    rc = main(["histogram", str(tmp_path / "roll2_linear.json"), "--csv", str(tmp_path / "again.csv")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "fit roll2_linear" in out and "simulating the optimum of roll2_linear" in err
    written = (tmp_path / "roll2_linear_damper_velocity.csv").read_text().splitlines()[1:]
    again = (tmp_path / "again.csv").read_text().splitlines()[1:]
    assert again == written
