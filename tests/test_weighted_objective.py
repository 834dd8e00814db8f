"""ISO 2631-1 frequency weighting inside the lap fits (#38 item 2): the weighting filter's
states integrated with the car (damper_casadi.emit.filtered), checked against the quarter
car's closed form, through the compiled sweep's derivatives, and in an exported objective."""

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
from fixtures_data import AMPLITUDE, FREQ, body_acceleration_per_road, sine_problem

from damper_casadi.analysis.iso2631 import weighting_factor
from damper_casadi.catalog import Model
from damper_casadi.fit.objectives import Comfort, Objective, ObjectiveError, VibrationDose


@pytest.fixture(scope="module")
def quarter():
    return Model.load("quarter_car_2dof")


def test_the_filtered_dynamics_respond_as_the_car_times_the_weighting(quarter):
    prob = sine_problem(quarter, [Comfort(weighting="wk")])
    dyn = prob.dynamics
    assert dyn.nx == quarter.dynamics.nx + 8 and dyn.output_names[-1] == "a_w.wk.cg"
    x, u = ca.SX.sym("x", dyn.nx), ca.SX.sym("u", 1)
    p = dyn.parameter_vector(quarter.values)
    A, B, C, D = (np.array(ca.Function("j", [x, u], [ca.jacobian(e, v)])(0, 0))
                  for e, v in ((dyn.rhs(x, u, p), x), (dyn.rhs(x, u, p), u), (dyn.outputs(x, u, p), x),
                               (dyn.outputs(x, u, p), u)))
    for f in (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 31.5):
        s = 2j * math.pi * f
        H = (C @ np.linalg.solve(s * np.eye(dyn.nx) - A, B) + D)[-1, 0]
        want = abs(body_acceleration_per_road(quarter, f)) * weighting_factor("wk", f)
        assert abs(H) == pytest.approx(want, rel=1e-9)
    # the car's own states are untouched, the filters start at rest
    x0 = prob.start_state()
    plain = dataclasses.replace(prob, objective_terms=Objective((Comfort(),)))
    assert x0.size == dyn.nx and np.all(x0[dyn.n_car:dyn.n_car + dyn.n_filter] == 0)
    np.testing.assert_array_equal(dyn.car_state(x0), plain.start_state())


def test_weighted_comfort_and_vdv_on_a_sine_road_equal_the_closed_form(quarter):
    """In steady state on a sine road of amplitude A the weighted acceleration is a sine of
    amplitude |T W| A: a_w = |T W| A / sqrt(2), VDV = (3/8 T)^(1/4) |T W| A over T seconds."""
    prob = sine_problem(quarter, [Comfort(weighting="wk"), Comfort(), VibrationDose()])
    v = prob.term_values()
    amp = abs(body_acceleration_per_road(quarter, FREQ)) * AMPLITUDE
    aw = amp * weighting_factor("wk", FREQ)[()]
    counted = 8.0 - 5.0
    assert set(v) == {"comfort [Wk]", "comfort", "vdv [Wk]"}
    assert v["comfort"] == pytest.approx(amp / math.sqrt(2), rel=1e-3)
    assert v["comfort [Wk]"] == pytest.approx(aw / math.sqrt(2), rel=1e-3)
    assert v["vdv [Wk]"] == pytest.approx((3 / 8 * counted) ** 0.25 * aw, rel=1e-3)
    # the trajectory carries the filter's states (with their units) and output
    tr = prob.simulate()
    head, data = tr.columns()
    assert len(head) == data.shape[1] and "a_w.wk.cg.xi1 [m/s]" in head and "a_w.wk.cg [m/s^2]" in head
    # given the model's own output units (as the result's CSV and MAT writers give them), the
    # filter's output keeps its unit and every column its name
    head2, data2 = tr.columns(quarter.dynamics.output_units)
    assert head2 == head and data2.shape == data.shape


def test_the_weighted_fit_converges_with_exact_derivatives_through_the_filter(quarter):
    prob = sine_problem(quarter, [Comfort(weighting="wk")], duration=3.0, settle=1.0, compiled=True)
    tr = prob.checked().transcribe()
    assert tr.sweep is not None  # the compiled sweep carries the filter's states
    pval = tr.parameters(prob.start_state(), 1.0)
    for z in (tr.z0 * 0.7, tr.z0 * 1.6):
        g = float(np.array(tr.gradient_fn(z, pval)).ravel()[0])
        e = 1e-5 * abs(z[0])
        fd = (float(tr.objective_fn(z + e, pval)) - float(tr.objective_fn(z - e, pval))) / (2 * e)
        assert g == pytest.approx(fd, rel=1e-5)
    res = prob.solve()
    assert res.success and 200.0 <= res.params["c"] <= 5000.0
    # the optimum is the minimum of the weighted measure along c (perturbed both ways)
    best = res.terms["comfort [Wk]"]
    for c in (res.params["c"] * 0.9, min(res.params["c"] * 1.1, 5000.0)):
        if abs(c - res.params["c"]) > 1e-6:
            assert prob.term_values({"c": c})["comfort [Wk]"] >= best * (1 - 1e-9)


def test_rk4_is_refused_on_the_weighting_filter_in_one_line(quarter):
    from damper_casadi.errors import StepError

    prob = sine_problem(quarter, [Comfort(weighting="wk")], integrator="rk4", dt=0.005, duration=2.0, settle=0.5)
    with pytest.raises(StepError, match=r"weighting's filter .*radau2.* dt <= 2\.\d+ ms") as e:
        prob.checked()
    assert "\n" not in str(e.value)


def test_an_unknown_weighting_is_refused_naming_what_is_allowed():
    with pytest.raises(ObjectiveError, match=r"weighting: unknown frequency weighting 'wz'; allowed: wk, wd, none"):
        Comfort(weighting="wz")
    assert Comfort(weighting="WK").weighting == "wk" and Comfort().label == "comfort"
    assert VibrationDose().label == "vdv [Wk]" and Comfort(weighting="wd").label == "comfort [Wd]"


def test_a_weighted_objective_is_in_the_exported_c(quarter, tmp_path):
    from damper_casadi.codegen.export import export_c

    prob = sine_problem(quarter, [Comfort(weighting="wk")], duration=1.5, settle=0.5)
    s = export_c(quarter, tmp_path / "c", problem=prob, check=True)
    assert all(v["pass"] for v in s["check"].values())
    import json

    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert "comfort [Wk]" in json.dumps(manifest)  # the exported objective is the weighted one
    # what the library computes (checked equal to these CasADi functions by check=True) is the
    # problem's weighted measure; its x0 is the car's own start, the filter at rest inside
    from damper_casadi.codegen.functions import problem_functions, problem_inputs

    obj = problem_functions(prob)[0]
    args = problem_inputs(prob)
    assert args["x0"].size == quarter.dynamics.nx
    got = float(obj.function(*[args[pt.name] for pt in obj.inputs]))
    assert got == pytest.approx(prob.term_values()["comfort [Wk]"], rel=1e-7)


def test_a_weighting_changes_nothing_of_an_unweighted_problem(quarter):
    prob = sine_problem(quarter, [Comfort()])
    assert prob.dynamics is quarter.dynamics and prob.signal_filters() == ()
    both = dataclasses.replace(prob, objective_terms=Objective((Comfort(), Comfort(weighting="wk", weight=2.0))))
    assert [f.name for f in both.signal_filters()] == ["a_w.wk.cg"]


def test_a_fits_ride_summary_is_the_weighted_signal_it_integrated():
    """Where the trajectory carries the CG's Wk filter (a fit that minimised it), the ride
    summary's a_w and VDV are of that signal; elsewhere the filter runs over the samples."""
    from types import SimpleNamespace

    from damper_casadi.analysis.iso2631 import ride_summary, vdv

    t = np.linspace(0.0, 2.0, 401)
    signals = {"body_acc": np.sin(2 * math.pi * 4.0 * t), "a_w.wk.cg": 0.5 * np.sin(2 * math.pi * 4.0 * t)}
    tr = SimpleNamespace(t=t, output_names=tuple(signals), output=signals.__getitem__)
    own = ride_summary(tr)
    assert own["filter"] == "integrated"
    assert own["a_w"] == pytest.approx(float(np.sqrt(np.mean(signals["a_w.wk.cg"] ** 2))), rel=1e-12)
    assert own["vdv"] == pytest.approx(vdv(t, signals["a_w.wk.cg"]), rel=1e-12)
    plain = ride_summary(SimpleNamespace(t=t, output_names=("body_acc",), output=signals.__getitem__))
    assert plain["filter"] == "sampled" and plain["a_w"] != pytest.approx(own["a_w"], rel=1e-3)
