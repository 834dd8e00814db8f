"""Anti-roll bars and angles in a topology: torsional springs (N*m/rad, "300 N*m/deg" reads),
Coordinate arithmetic, outputs of a spring between angles in rad and N*m, the bundled 7DOF
car's bars (off by default, so the thesis's tables hold), RMS names of real points only, and
no silent road track for a model that does not give one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from damper_casadi.catalog import Model
from damper_casadi.symbolic import Body, Coordinate, Input, Spring, Topology, Tyre, symbol


def test_coordinate_arithmetic_gives_expressions_with_other_coordinates():
    a, b = Coordinate("a"), Coordinate("b", kind="rotation")
    t = symbol("t")
    assert (a - b) == a.symbol - b.symbol and (a + b) == a.symbol + b.symbol
    assert (a - b) / t == (a.symbol - b.symbol) / t and 2 * a == 2 * a.symbol and -a == -a.symbol
    assert (1 - a) == 1 - a.symbol and a * b == a.symbol * b.symbol and a ** 2 == a.symbol ** 2


def test_a_torsional_stiffness_reads_per_degree_in_si():
    from damper_casadi.params import ParamSpec, parse_value

    spec = ParamSpec("karb_f", "torsional_stiffness", "front anti-roll bar", "nonnegative")
    si = parse_value("p.toml", "full_car_7dof", "karb_f", "300 N*m/deg", spec, "si")[0]
    assert si == pytest.approx(300 * 180 / math.pi, rel=1e-12)
    from damper_casadi.errors import ParameterError

    with pytest.raises(ParameterError, match="torsional"):
        parse_value("p.toml", "full_car_7dof", "karb_f", "300 N/m", spec, "si")


def test_a_spring_between_angles_is_torsional():
    roll, pitch = Coordinate("roll", kind="rotation"), Coordinate("pitch", kind="rotation")
    z = Coordinate("z")
    assert Spring("s", roll, pitch, 1.0).angular and not Spring("s", z, 0, 1.0).angular
    arb = Spring("arb", roll, (z - 0) / symbol("t"), symbol("k"), angular=True)
    assert (arb.deflection_unit, arb.force_unit) == ("rad", "N*m")


def test_the_7dof_anti_roll_bars_add_the_closed_form_stiffness_and_leave_heave():
    """V = karb/2 (roll - (z_l - z_r)/t)^2 per axle: K gains karb_f + karb_r on roll,
    karb/t^2 on each wheel, -karb/t between roll and a left wheel (+ for a right one) and
    -karb/t^2 between an axle's wheels; heave and pitch rows do not change."""
    plain = Model.load("full_car_7dof")
    bars = Model.load("full_car_7dof", anti_roll_bars=True)
    assert bars.values["karb_f"] == 0.0 and bars.values["karb_r"] == 0.0  # off in the bundled set
    assert bars.kind("karb_f") == "torsional_stiffness"
    v = dict(bars.values, karb_f=300 * 180 / math.pi, karb_r=150 * 180 / math.pi)
    K0 = np.array(plain.eom.linearise(plain.values).K, dtype=float)
    K1 = np.array(bars.eom.linearise(v).K, dtype=float)
    names = [c.name for c in bars.topology.coordinates]
    i = {n: names.index(n) for n in names}
    dK = K1 - K0
    tf, tr = v["tf"], v["tr"]
    kf, kr = v["karb_f"], v["karb_r"]
    assert dK[i["roll"], i["roll"]] == pytest.approx(kf + kr, rel=1e-12)
    assert dK[i["zlf"], i["zlf"]] == pytest.approx(kf / tf ** 2, rel=1e-12)
    assert dK[i["zrr"], i["zrr"]] == pytest.approx(kr / tr ** 2, rel=1e-12)
    assert dK[i["roll"], i["zlf"]] == pytest.approx(-kf / tf, rel=1e-12)
    assert dK[i["roll"], i["zrf"]] == pytest.approx(kf / tf, rel=1e-12)
    assert dK[i["zlf"], i["zrf"]] == pytest.approx(-kf / tf ** 2, rel=1e-12)
    for n in ("Z", "pitch"):
        np.testing.assert_allclose(dK[i[n]], 0.0, atol=1e-9 * np.abs(K0).max())
    dyn = bars.dynamics
    units = dict(zip(dyn.output_names, dyn.output_units))
    assert units["arb_f.deflection"] == "rad" and units["arb_f.force"] == "N*m"


def test_rms_names_real_points_only():
    """A spring whose upper end is a coordinate names that coordinate's acceleration; a
    torsional spring's end is an angle and gets none."""
    from damper_casadi.analysis.random_road import rms_response

    bars = Model.load("full_car_7dof", anti_roll_bars=True)
    bars_v = dict(bars.values, karb_f=5000.0, karb_r=2000.0)
    names = set(rms_response(bars, 1e-6, bars_v, speed=20.0).rms)
    assert "body_lf.acceleration" in names and not any(n.startswith("body_arb") for n in names)
    assert "arb_f.travel" in names  # its twist (rad), a real quantity
    zs, zn = Coordinate("zs"), Coordinate("zn")
    zu = Coordinate("zu")
    s = {n: symbol(n) for n in ("ms", "mu", "k", "ks", "kt", "b", "d")}
    from damper_casadi.symbolic import Damper, Inerter, LinearDamperLaw

    top = Topology("layout_s", coordinates=(zs, zn, zu), inputs=(Input("y", "m", "road"),),
                   bodies=(Body("body", s["ms"], zs), Body("wheel", s["mu"], zu)),
                   elements=(Spring("k", zs, zu, s["k"]), Spring("ks", zs, zn, s["ks"]),
                             Inerter("b", zn, zu, s["b"]), Damper("d", zn, zu, LinearDamperLaw(s["d"])),
                             Tyre("tyre", zu, symbol("y"), s["kt"])))
    m = Model.from_topology(top, {"ms": 56.0, "mu": 14.0, "k": 20e3, "ks": 60e3, "kt": 96e3, "b": 20.0, "d": 1500.0})
    names = set(rms_response(m, 1e-6).rms)
    assert "zs.acceleration" in names and not any(n.startswith("body_") for n in names)


def test_a_model_without_a_track_must_say_its_road_track(tmp_path):
    """Left and right road inputs and no tf/tr/L parameters: the road's track is asked for,
    not silently 1.24 m; a [road] track settles it."""
    from damper_casadi.errors import ParameterError
    from damper_casadi.fit.problem_file import make_lap, make_roads

    zl, zr = Coordinate("zl"), Coordinate("zr")
    s = {n: symbol(n) for n in ("m", "kt")}
    top = Topology("two_wheels", coordinates=(zl, zr),
                   inputs=(Input("road_lf", "m", "left road"), Input("road_rf", "m", "right road")),
                   bodies=(Body("l", s["m"], zl), Body("r", s["m"], zr)),
                   elements=(Tyre("tl", zl, symbol("road_lf"), s["kt"]), Tyre("tr_", zr, symbol("road_rf"), s["kt"])))
    m = Model.from_topology(top, {"m": 20.0, "kt": 1e5})
    lap = make_lap("default", 0.005, quick=True)
    with pytest.raises(ParameterError, match=r"left and right road inputs .* \[road\] table \(track"):
        make_roads({"kind": "iso8608"}, lap, m)
    roads = make_roads({"kind": "iso8608", "track": 1.1}, lap, m)
    assert roads is not None
