"""Every damper law through the root locus (#35 item 4): the gain is the law's small-signal slope
(dF/dv at rest), the locus ends at the poles of the model linearised at its own values, and a
law's slope is what sympy's derivative of its force gives."""

import numpy as np
import pytest
import sympy as sp

from damper_casadi import Model
from damper_casadi.analysis.linear import state_space
from damper_casadi.analysis.rootlocus import damper_slopes, root_locus
from damper_casadi.cli import main
from damper_casadi.symbolic.elements import KneeDamperLaw, LinearDamperLaw, small_signal_slope

LAWS = ("linear", "knee", "asymmetric_knee", "multi_knee", "spline")


def test_the_small_signal_slope_of_the_closed_forms():
    c, c1, c2, vt = sp.symbols("c c1 c2 vt", positive=True)
    assert sp.simplify(small_signal_slope(LinearDamperLaw(c)) - c) == 0
    assert sp.simplify(small_signal_slope(KneeDamperLaw(c1, c2, vt)) - c1) == 0


@pytest.mark.parametrize("law", LAWS)
def test_the_root_locus_of_every_law_ends_at_the_linearised_poles(law):
    model = Model.load("quarter_car_2dof", damper=law)
    rl = root_locus(model, "all", points=21)
    vals = dict(model.values)
    slope = float(np.mean([float(x.subs({s: vals[s.name] for s in x.free_symbols})) for _, x, _ in
                           damper_slopes(model)]))
    assert rl.gains[-1] == pytest.approx(slope, rel=1e-12) and rl.gains[0] == 0.0
    want = np.sort_complex(np.linalg.eigvals(state_space(model, vals).A))
    got = np.sort_complex(rl.poles[-1])
    assert np.allclose(got, want, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("law", ("asymmetric_knee", "spline"))
def test_root_locus_command_of_the_nonlinear_laws(law, capsys):
    assert main(["root-locus", "quarter_car_2dof", "--option", f"damper={law}", "--json"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    model = Model.load("quarter_car_2dof", damper=law)
    vals = dict(model.values)
    slope = np.mean([float(x.subs({s: vals[s.name] for s in x.free_symbols})) for _, x, _ in damper_slopes(model)])
    # the sweep ends at the law's slope at rest, moving the parameters that scale its force
    assert out["gain_unit"] == "N*s/m" and out["to"] == pytest.approx(slope, rel=1e-9) and out["from"] == 0.0
    assert len(out["parameters"]) > 1 and all(p in vals for p in out["parameters"])
