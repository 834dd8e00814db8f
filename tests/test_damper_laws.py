"""Damper laws a shock shop can build: the asymmetric knee, the multi-knee and the spline
law (smooth, dissipative, reducing to the knee law where they should), the constraints a real
damper meets, and the dyno table."""

from __future__ import annotations

import json

import numpy as np
import pytest
import sympy as sp

from damper_casadi.symbolic import AsymmetricKneeLaw, KneeDamperLaw, MultiKneeLaw, SplineDamperLaw
from damper_casadi.symbolic.elements import SPLINE_VELOCITIES

V = sp.Symbol("v")
GRID = np.linspace(-3.0, 3.0, 60001)


def f(law):
    return sp.lambdify(V, law.force(V), "numpy")


def test_asymmetric_knee_with_equal_sides_is_the_knee_law():
    a = f(AsymmetricKneeLaw(2000, 700, 0.05, 2000, 700, 0.05))(GRID)
    k = f(KneeDamperLaw(2000, 700, 0.05))(GRID)
    np.testing.assert_allclose(a, k, rtol=1e-12, atol=1e-9)


def test_asymmetric_knee_sides_and_smoothness():
    law = AsymmetricKneeLaw(1500, 500, 0.05, 2500, 900, 0.06)
    F = f(law)(GRID)
    knee_b = f(KneeDamperLaw(1500, 500, 0.05))
    knee_r = f(KneeDamperLaw(2500, 900, 0.06))
    for v in (0.1, 0.5, 2.0):  # beyond the blend each side is its own knee law
        assert f(law)(v) == pytest.approx(knee_r(v), rel=1e-6)
        assert f(law)(-v) == pytest.approx(knee_b(-v), rel=1e-6)
    assert f(law)(0.0) == 0.0
    assert np.all(F * GRID >= 0)  # dissipative
    slope = sp.lambdify(V, sp.diff(law.force(V), V))(0.0)
    assert slope == pytest.approx((1500 + 2500) / 2, rel=1e-12)  # C1 through zero: the mean slope
    curvature = sp.lambdify(V, sp.diff(law.force(V), V, 2))(GRID)
    assert np.all(np.isfinite(curvature))


def test_multi_knee_reduces_to_the_knee_and_is_digressive():
    one = f(MultiKneeLaw((2000, 700), (0.05,)))(GRID)
    np.testing.assert_allclose(one, f(KneeDamperLaw(2000, 700, 0.05))(GRID), rtol=1e-12, atol=1e-9)
    law = MultiKneeLaw((3000, 1500, 600), (0.03, 0.15))
    d = sp.lambdify(V, sp.diff(law.force(V), V))
    assert d(0.0) == pytest.approx(3000, rel=1e-12)
    assert d(3.0) == pytest.approx(600, rel=1e-3)
    assert 600 < d(0.07) < 3000
    assert law.ordered_pairs[0] == (1500, 3000)


def test_spline_law_passes_near_its_points_and_keeps_their_shape():
    reb = (100.0, 180.0, 300.0, 450.0, 650.0)
    bump = (60.0, 100.0, 170.0, 260.0, 380.0)
    law = SplineDamperLaw(SPLINE_VELOCITIES, reb, bump)
    g = f(law)
    np.testing.assert_allclose(g(np.array(SPLINE_VELOCITIES)), reb, rtol=1e-11)
    np.testing.assert_allclose(-g(-np.array(SPLINE_VELOCITIES)), bump, rtol=1e-11)
    F = g(GRID)
    assert g(0.0) == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(F) > 0)  # monotone, as its points are
    assert np.all(F * GRID >= 0)
    # beyond the last point: the last control segment's slope, within 2 % of the points' last
    # segment (the control forces move the points by the rounding's 1-2 %)
    assert (g(3.0) - g(2.0)) == pytest.approx((650 - 450) / 0.2, rel=0.02)
    with pytest.raises(ValueError, match="need 5 rebound and bump forces"):
        SplineDamperLaw(SPLINE_VELOCITIES, reb[:3], bump)


def test_a_progressive_spline_passes_through_its_points_and_stays_monotone():
    """Random monotone curves, their segment slopes within a factor of ten: through every point
    to 1e-11 and monotone; the rounded curve of the points themselves (exact=False) misses a
    progressive curve's points by several percent."""
    v = sp.Symbol("v")
    rng = np.random.default_rng(7)
    V = np.array(SPLINE_VELOCITIES)
    grid = np.linspace(-0.6, 0.6, 2001)
    for _ in range(20):
        reb, bump = (np.cumsum(np.exp(rng.uniform(0, np.log(10), 5)) * 1000 * np.diff([0, *V])) for _ in range(2))
        g = sp.lambdify(v, SplineDamperLaw(V, tuple(reb), tuple(bump)).force(v), "numpy")
        np.testing.assert_allclose(g(V), reb, rtol=1e-11)
        np.testing.assert_allclose(-g(-V), bump, rtol=1e-11)
        assert np.all(np.diff(g(grid)) > 0)
    reb = (25.0, 75.0, 225.0, 675.0, 2025.0)  # the slope triples at every point
    loose = sp.lambdify(v, SplineDamperLaw(V, reb, reb, exact=False).force(v), "numpy")
    assert np.max(np.abs(loose(V) / np.array(reb) - 1)) > 0.02


def test_roles_of_the_new_laws():
    from damper_casadi.catalog import Model

    for damper, kinds in (("asymmetric_knee", {"c1f_bump": "damping", "vtf_reb": "velocity"}),
                          ("multi_knee", {"cf_0": "damping", "vkf_2": "velocity"}),
                          ("spline", {"Ff_reb_1": "force", "Fr_bump_5": "force"})):
        m = Model.load("full_car_7dof", damper=damper, inerters=False)
        for name, kind in kinds.items():
            assert m.kind(name) == kind
    m = Model.load("full_car_7dof", damper="asymmetric_knee", inerters=False)
    assert ("c2f_bump", "c1f_bump") in m.topology.ordered_parameter_pairs()


@pytest.mark.parametrize("damper", ["asymmetric_knee", "multi_knee", "spline"])
def test_emitted_law_equals_sympy(damper):
    """The emitted CasADi force (in the C export's damper_force) equals the SymPy law."""
    from damper_casadi.catalog import Model
    from damper_casadi.fit.damper_constraints import law_functions
    from damper_casadi.symbolic import Damper

    m = Model.load("quarter_car_2dof", damper=damper)
    (name, fn), = law_functions(m)
    law = next(e.law for e in m.topology.elements if isinstance(e, Damper))
    subs = {s: m.values[s.name] for s in law.force(V).free_symbols if s != V}
    ref = sp.lambdify(V, law.force(V).subs(subs))
    for v in (-1.3, -0.2, -0.01, 0.0, 0.004, 0.07, 0.9):
        assert float(fn(v, m.p())[0]) == pytest.approx(float(ref(v)), rel=1e-12, abs=1e-12)


def _quick_asym(**constraints):
    import dataclasses

    from damper_casadi.fit.damper_constraints import DamperConstraints
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    spec = load_problem_spec("full7_asym_knee")
    spec = dataclasses.replace(spec, integrator="rk4", hessian="limited-memory", max_iter=60,
                               free={k: (lo, 3000.0, ini) for k, (lo, hi, ini) in spec.free.items()},
                               damper_constraints=DamperConstraints(**constraints) if constraints else None)
    return build_problem(spec, quick=True)


def test_rebound_ge_bump_holds_at_the_optimum():
    from damper_casadi.fit.damper_constraints import law_functions

    prob = _quick_asym(rebound_ge_bump=True, max_force=1500.0)
    r = prob.solve()
    assert r.status in ("Solve_Succeeded", "Maximum_Iterations_Exceeded")
    vals = {**prob.base_values(), **r.params}
    p = prob.model.dynamics.parameter_vector(vals)
    v = np.geomspace(0.005, 3.0, 24)
    for _, fn in law_functions(prob.model):
        fr = np.array([float(fn(x, p)[0]) for x in v])
        fb = np.array([float(fn(-x, p)[0]) for x in v])
        assert np.all(fr + fb >= -1e-6 * np.max(np.abs(fr)))  # rebound at least bump
        assert np.all(np.abs(fr) <= 1500 * (1 + 1e-6)) and np.all(np.abs(fb) <= 1500 * (1 + 1e-6))


def test_bad_constraint_values(tmp_path, capsys):
    from damper_casadi.cli import main

    p = tmp_path / "p.toml"
    for body, fragment in (('rebound_ge_bump = "true"', "must be true or false (a TOML boolean, not a string)"),
                           ('c2_le_c1 = "false"', "c2_le_c1 = 'false' must be true or false"),
                           ('max_force = "-3 kN"', "must be positive"),
                           ('max_slope = "3 kN"', "expected a damping")):
        p.write_text('[problem]\nmodel = "full_car_7dof"\noptions = { damper = "knee", inerters = false }\n'
                     '[free]\nc1f = { lower = "100 N*s/m", upper = "3000 N*s/m" }\n'
                     f"[constraints]\n{body}\n")
        rc = main(["solve", str(p), "--quick"])
        out, err = capsys.readouterr()
        assert rc == 2 and fragment in err and err.count("\n") == 1, (body, err)


# --- the dyno table ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    from damper_casadi.cli import main

    out = tmp_path_factory.mktemp("fit")
    assert main(["solve", "full7_knee4", "--quick", "--out", str(out)]) == 0
    return out / "full7_knee4.json"


def test_damper_table_values_units_and_motion_ratio(fitted, capsys, tmp_path):
    from damper_casadi.cli import main

    d = json.loads(fitted.read_text())
    assert set(d["dampers"]) == {"damper_lf", "damper_lr"}
    assert (fitted.parent / "full7_knee4_dampers.csv").exists()  # solve --out writes the table beside
    rc = main(["damper-table", str(fitted), "--velocities", "1,5,10 in/s", "--json"])
    t = json.loads(capsys.readouterr().out)
    assert rc == 0 and t["columns"][:2] == ["velocity [m/s]", "velocity [in/s]"]
    vals = {**d["fixed"], **d["params"]}
    knee = f(KneeDamperLaw(vals["c1f"], vals["c2f"], vals["vtf"]))
    rows = np.array(t["rows"])
    np.testing.assert_allclose(rows[:, 1], [-10, -5, -1, 1, 5, 10])
    np.testing.assert_allclose(rows[:, 2], knee(rows[:, 0]), rtol=1e-12)  # front [N]
    np.testing.assert_allclose(rows[:, 3], knee(rows[:, 0]) / 4.4482216152605, rtol=1e-12)  # [lbf]
    # at the damper with motion ratio 0.8: v_d = 0.8 v_w, F_d = F_w / 0.8
    rc = main(["damper-table", str(fitted), "--velocities", "0.1 m/s", "--units", "si", "--motion-ratio", "0.8",
               "--json"])
    t = json.loads(capsys.readouterr().out)
    assert "at the damper (motion ratio 0.8)" in t["where"]
    assert t["rows"][1][1] == pytest.approx(knee(0.1 / 0.8) / 0.8, rel=1e-12)
    png, csv = tmp_path / "c.png", tmp_path / "t.csv"
    assert main(["damper-table", str(fitted), "--plot", str(png), "--out", str(csv)]) == 0
    assert png.stat().st_size > 10_000 and csv.read_text().startswith("# damper dyno table: at the wheel")
    capsys.readouterr()


def test_the_dyno_loop_in_numbers_is_the_closed_form_of_a_linear_damper(fitted, capsys):
    """x = (S/2) sin(w t): a linear damper c peaks at c w S/2 and dissipates pi c w (S/2)^2 per
    cycle; the knee law, softer above its knee, dissipates less than its low-speed slope would."""
    from damper_casadi.cli import main
    from damper_casadi.dyno import DamperCurve, loop_summary

    c, S, f = 1500.0, 0.03, 3.0
    w = 2 * np.pi * f
    lin = DamperCurve("d", "LinearDamperLaw", ("d",), "c*v", {"c": c}, {"c": "c"})
    lp = loop_summary([lin], S, f)
    assert lp["peak_speed_m_s"] == pytest.approx(w * S / 2, rel=1e-12)
    assert lp["dampers"]["d"]["peak_rebound_N"] == pytest.approx(c * w * S / 2, rel=1e-9)
    assert lp["dampers"]["d"]["peak_bump_N"] == pytest.approx(-c * w * S / 2, rel=1e-9)
    assert lp["dampers"]["d"]["energy_per_cycle_J"] == pytest.approx(np.pi * c * w * (S / 2) ** 2, rel=1e-6)
    rc = main(["damper-table", str(fitted), "--stroke", "0.025", "--frequency", "2", "--json"])
    loop = json.loads(capsys.readouterr().out)["dyno_loop"]
    d = json.loads(fitted.read_text())
    vals = {**d["fixed"], **d["params"]}
    front = loop["dampers"]["damper_lf"]
    assert rc == 0 and 0 < front["energy_per_cycle_J"] <= np.pi * vals["c1f"] * (4 * np.pi) * 0.0125 ** 2
    rc = main(["damper-table", str(fitted), "--stroke", "0.025", "--frequency", "2"])
    assert rc == 0 and "dyno loop: 25 mm stroke at 2 Hz (peak piston speed 0.1571 m/s)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv,fragment",
    [
        (["--velocities", "1,x in/s"], "'x' is not a number"),
        (["--velocities", "1,2 kg"], "'kg' is not a unit of velocity"),
        (["--velocities", "0,2 in/s"], "must be a positive speed"),
        (["--motion-ratio", "-1"], "--motion-ratio -1.0: must be positive"),
        (["--stroke", "0", "--plot", "x.png"], "--stroke 0.0: the dyno test's stroke [m] must be a positive"),
        (["--stroke", "0"], "--stroke 0.0: the dyno test's stroke [m] must be a positive"),  # without --plot too
        (["--frequency", "nan"], "--frequency nan: the dyno test's frequency [Hz] must be a positive"),
        (["--velocities", "1,2"], "give the list's unit after it, e.g. '1,2 in/s'"),  # was read as m/s
        (["--plot", "x.txt"], "plot output 'x.txt': .txt is not an image format; allowed: "),  # was a traceback
    ],
)
def test_damper_table_bad_input(fitted, capsys, tmp_path, argv, fragment):
    from damper_casadi.cli import main

    rc = main(["damper-table", str(fitted), *argv])
    out, err = capsys.readouterr()
    assert rc == 2 and fragment in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_damper_table_of_a_file_without_dampers(tmp_path, capsys):
    from damper_casadi.cli import main

    p = tmp_path / "r.json"
    p.write_text('{"name": "old"}')
    rc = main(["damper-table", str(p)])
    assert rc == 2 and "has no 'dampers' section" in capsys.readouterr().err


def _edited(fitted, tmp_path, edit):
    d = json.loads(fitted.read_text())
    edit(d)
    p = tmp_path / "r.json"
    p.write_text(json.dumps(d))
    return p


def test_a_result_files_formula_never_runs_as_code(fitted, tmp_path, capsys, monkeypatch):
    """#25: the law is rebuilt from its recorded class and fields; the 'force' formula is for the
    reader and is never evaluated, so a result file whose formula is Python runs nothing."""
    from damper_casadi.cli import main

    monkeypatch.chdir(tmp_path)

    def hostile(d):
        for law in d["dampers"].values():
            law["force"] = "__import__('os').system('touch PWNED')"

    rc = main(["damper-table", str(_edited(fitted, tmp_path, hostile)), "--json"])
    assert rc == 0 and not (tmp_path / "PWNED").exists()
    assert json.loads(capsys.readouterr().out)["rows"]  # the table, from the recorded fields

    def hostile_field(d):
        d["dampers"]["damper_lf"]["fields"]["c1"] = "__import__('os').system('touch PWNED')"

    rc = main(["damper-table", str(_edited(fitted, tmp_path, hostile_field))])
    err = capsys.readouterr().err
    assert rc == 2 and not (tmp_path / "PWNED").exists()
    assert "KneeDamperLaw field 'c1'" in err and "allowed are a parameter name" in err and err.count("\n") == 1


@pytest.mark.parametrize("edit,fragment", [
    (lambda d: d["dampers"]["damper_lf"].pop("fields"), "has no law fields (the file is from an older version"),
    (lambda d: d["dampers"]["damper_lf"].update(law="os.system"), "law 'os.system' is not a bundled damper law"),
    (lambda d: d["dampers"]["damper_lf"]["fields"].update(k=1.0), "KneeDamperLaw has no field(s) k"),
    (lambda d: d["dampers"].update(damper_lf=[1, 2]), "damper 'damper_lf' must be a table"),
    (lambda d: d["params"].update(c1f="fast"), "parameter c1f = 'fast' must be a finite number"),
    (lambda d: d["dampers"]["damper_lf"]["fields"].update(c1="c9"), "its law needs c9, which the file does not give"),
])
def test_a_bad_law_record_is_one_line(fitted, tmp_path, capsys, edit, fragment):
    from damper_casadi.cli import main

    rc = main(["damper-table", str(_edited(fitted, tmp_path, edit))])
    err = capsys.readouterr().err
    assert rc == 2 and fragment in err and err.count("\n") == 1, err


def test_every_bundled_law_is_rebuilt_from_its_record():
    import sympy as sp

    from damper_casadi.catalog import Model
    from damper_casadi.symbolic import Damper
    from damper_casadi.symbolic.elements import DAMPER_LAWS, law_from_record, law_record

    v = sp.Symbol("v")
    for kind in ("linear", "knee", "asymmetric_knee", "multi_knee", "spline"):
        law = next(e.law for e in Model.load("full_car_7dof", damper=kind).topology.elements
                   if isinstance(e, Damper))
        record = law_record(law)
        assert record["law"] in DAMPER_LAWS and json.loads(json.dumps(record)) == record
        want = law.force(v)
        want = want.subs({s: sp.Symbol(s.name) for s in want.free_symbols})
        assert sp.simplify(law_from_record(record).force(v) - want) == 0, kind
    # a parameter times a number (merged corners) is a field too; an expression of several is not
    assert law_record(KneeDamperLaw(2 * sp.Symbol("c"), sp.Symbol("c"), 0.05))["fields"]["c1"] == \
        {"parameter": "c", "times": 2.0}
    assert law_record(KneeDamperLaw(sp.Symbol("c") + sp.Symbol("d"), sp.Symbol("c"), 0.05)) is None


def test_a_law_parameter_named_v_is_not_the_dyno_velocity():
    """#25: a knee whose velocity parameter is named v collided with the table's own velocity."""
    from damper_casadi.dyno import DamperCurve

    c = DamperCurve("d", "KneeDamperLaw", ("d",), "", {"c1": 2000.0, "c2": 500.0, "v": 0.05},
                    {"c1": "c1", "c2": "c2", "vt": "v"})
    speeds = np.array([-0.2, 0.01, 0.3])
    np.testing.assert_allclose(c.force(speeds), f(KneeDamperLaw(2000.0, 500.0, 0.05))(speeds), rtol=1e-12)
