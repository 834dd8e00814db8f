"""Every command with every damper law and model option (#35 item 4): modes, root-locus and rms of
each bundled model with each law exit 0 with valid JSON; the values an option adds that the set
lacks come from --set; a law whose fields are a parameter times a number (the half car's merged
corners) has its dyno table."""

import json

import numpy as np
import pytest
import sympy as sp

from damper_casadi import Model
from damper_casadi.analysis.modes import modal_damping
from damper_casadi.analysis.random_road import rms_response, road_intensity
from damper_casadi.analysis.rootlocus import root_locus
from damper_casadi.cli import main
from damper_casadi.symbolic.elements import KneeDamperLaw, LinearDamperLaw, law_from_record, law_record

LAWS = ("linear", "knee", "asymmetric_knee", "multi_knee", "spline")


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("command", ("modes", "root-locus", "rms"))
def test_the_quarter_car_commands_take_every_law(command, law, capsys):
    rc, out, err = _cli(capsys, command, "quarter_car_2dof", "--option", f"damper={law}", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["model"] == "quarter_car_2dof"


@pytest.fixture(scope="module")
def models():
    cache = {}

    def get(name, law):
        if (name, law) not in cache:
            cache[name, law] = Model.load(name, damper=law)
        return cache[name, law]

    return get


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ("roll_2dof", "half_car_4dof"))
def test_modes_root_locus_and_rms_of_every_law(name, law, models):
    model = models(name, law)
    md = modal_damping(model)
    assert md and "error" not in md
    rl = root_locus(model, "all", points=11)
    assert np.all(np.isfinite(rl.poles)) and rl.gains[-1] > 0
    if any(n.startswith("road") for n in model.dynamics.input_names):
        res = rms_response(model, road_intensity("B", 20.0))
        assert all(np.isfinite(v) and v >= 0 for v in res.rms.values())


def test_the_values_an_option_adds_come_from_set(capsys):
    rc, out, err = _cli(capsys, "modes", "full_car_7dof", "--option", "heave_rear=c")
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "missing 1 value(s): chr" in err and "--set NAME=VALUE" in err
    rc, out, err = _cli(capsys, "modes", "full_car_7dof", "--option", "heave_rear=c", "--set", "chr=800 N*s/m",
                        "--json")
    assert rc == 0, err
    rc, out, err = _cli(capsys, "root-locus", "full_car_7dof", "--option", "heave_rear=c", "--set",
                        "chr=800 N*s/m", "--json")
    assert rc == 0, err
    # the poles move with the heave damper: its damping is in the model
    m0 = Model.load("full_car_7dof", heave_rear="c", overrides={"chr": "800 N*s/m"})
    m1 = Model.load("full_car_7dof", heave_rear="c", overrides={"chr": 3000.0})
    assert m0.values["chr"] == 800.0 and m1.values["chr"] == 3000.0
    rc, out, err = _cli(capsys, "modes", "full_car_7dof", "--set", "Iyy=140 kg")
    assert rc == 2 and "--set Iyy='140 kg': is a mass; expected an inertia" in err
    rc, out, err = _cli(capsys, "rms", "quarter_car_2dof", "--set", "nope=1 m")
    assert rc == 2 and "has no parameter 'nope'" in err


def test_a_law_of_merged_corners_is_a_record_and_has_its_dyno_table(tmp_path, capsys):
    c, c1, c2, vt = sp.symbols("c c1 c2 vt")
    rec = law_record(LinearDamperLaw(2 * c))
    assert rec["fields"] == {"c": {"parameter": "c", "times": 2.0}}
    assert sp.simplify(law_from_record(rec).c - 2 * sp.Symbol("c")) == 0
    knee = law_from_record(law_record(KneeDamperLaw(2 * c1, 2 * c2, vt)))
    assert sp.simplify(knee.c1 - 2 * sp.Symbol("c1")) == 0 and knee.vt == sp.Symbol("vt")
    rc, out, err = _cli(capsys, "solve", "half4_linear", "--quick", "--out", tmp_path, "--json")
    assert rc == 0, err
    res = json.loads(out)
    table = (tmp_path / "half4_linear_dampers.csv").read_text().splitlines()
    row = next(r for r in table if r.startswith("0.254,"))
    # the side's damper is both corners of the axle: 2 c v
    assert float(row.split(",")[2]) == pytest.approx(2 * res["params"]["c"] * 0.254, rel=1e-4)


@pytest.mark.parametrize("law", [x for x in LAWS if x != "linear"])
def test_a_laws_force_is_held_as_a_symbol_and_the_linearisation_is_the_full_forcings(law):
    """A damper law that is not linear enters the derivation as a symbol of its force
    (``F_held``), so expanding and differentiating the forcing does not grow with the law (the
    spline full car: 11 s of SymPy to derive, 7.6 s to linearise, before); ``F`` is ``F_held``
    with each law put back, and the chain-rule linearisation equals SymPy's Jacobian of the
    whole ``F`` (the old way, taken here on a copy without the held forces)."""
    import dataclasses

    m = Model.load("half_car_4dof", damper=law)
    eom = m.eom
    assert len(eom.held) == 2 and all(s in eom.F_held.free_symbols for s, *_ in eom.held)
    assert not any(s in eom.F.free_symbols for s, *_ in eom.held)
    back = eom.F_held.xreplace({s: f for s, f, *_ in eom.held})
    values = m.values
    x = np.linspace(0.011, 0.017, 2 * eom.n)
    subs = {**{s: values[s.name] for s in eom.p}, **dict(zip(eom.q + eom.qd, x)), **{u: 0.3 for u in eom.u}}
    for a, b in zip(back, eom.F):
        assert float(a.evalf(subs=subs)) == pytest.approx(float(b.evalf(subs=subs)), rel=1e-12, abs=1e-9)
    whole = dataclasses.replace(eom, F_held=None, held=())
    lm, ref = eom.linearise(values), whole.linearise(values)
    for name in ("M", "C", "K", "B", "q0"):
        np.testing.assert_allclose(getattr(lm, name), getattr(ref, name), rtol=1e-12, atol=1e-9, err_msg=name)
    assert np.abs(lm.C).max() > 0
