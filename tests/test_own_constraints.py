"""Own constraints in Python on the lap NLP (#39 item 4): FitProblem.subject_to with the
NLP's CasADi symbols; the constraint holds at the optimum, is active there with a non-zero
multiplier, and costs objective; in single shooting (the compiled sweep's tangent rows) and in
multiple shooting; malformed ones refused by name."""

import dataclasses
import json

import numpy as np
import pytest

from damper_casadi.fit.own_constraints import ConstraintError
from damper_casadi.fit.problem_file import load_problem
from damper_casadi.fit.result import FitResult


@pytest.fixture(scope="module")
def knee4():
    prob = load_problem("full7_knee4", quick=True)
    return prob, prob.solve()


def test_a_peak_damper_force_bound_is_held_and_active_at_the_optimum(knee4):
    """The README's example: the front-left damper's force within 80 % of what the
    unconstrained optimum asks of it, at every step of the lap."""
    prob, free = knee4
    assert free.success and not free.constraints
    lim = 0.8 * float(np.max(np.abs(free.trajectory.output("damper_lf.force")[:-1])))

    def peak_force(nlp):
        F = nlp.output("damper_lf.force")
        assert F.shape == (1, nlp.N) and nlp.t.size == nlp.N
        return F, -lim, lim

    res = prob.subject_to(peak_force, "peak front-left damper force").solve()
    assert res.success
    c = res.constraints["peak front-left damper force"]
    assert c["rows"] == res.trajectory.t.size - 1 and c["active"] and c["active_rows"] >= 1
    assert c["max_abs_multiplier"] > 1e-8  # it holds the optimum back
    assert max(-c["min"], c["max"]) == pytest.approx(lim, rel=1e-6)
    # the converged simulation at the optimum keeps it too (the fit's own step is near it)
    assert np.max(np.abs(res.trajectory.output("damper_lf.force")[:-1])) <= lim * (1 + 1e-4)
    assert res.objective > free.objective  # the bound costs load transfer (minimised)
    assert res.params != free.params
    back = FitResult.from_dict(json.loads(json.dumps(res.to_dict())))
    assert back.constraints == res.constraints
    assert res.spec == {}  # no problem file describes a Python constraint


def test_states_and_parameters_in_multiple_shooting():
    """On the quarter car over a sine road (comfort minimised, which wants a soft damper), the
    wheel's velocity held within 90 % of what the comfort optimum lets it reach, and the damping
    at least 300 N*s/m: multiple shooting, the rows from the shooting intervals' steps."""
    from fixtures_data import sine_problem

    from damper_casadi.catalog import Model
    from damper_casadi.fit.objectives import Comfort

    prob = dataclasses.replace(sine_problem(Model.load("quarter_car_2dof"), [Comfort()], duration=3.0, settle=1.0),
                               transcription="multiple_shooting", steps_per_interval=50)
    free = prob.solve()
    assert free.success
    wheel = list(prob.model.dynamics.state_names).index("x2_dot")
    band = 0.9 * float(np.max(np.abs(free.trajectory.x[:-1, wheel])))

    def wheel_speed(nlp):
        return [(nlp.state("x2_dot"), -band, band), (nlp.theta("c"), 300.0, None)]

    res = prob.subject_to(wheel_speed).solve()
    assert res.success
    c = res.constraints["wheel_speed"]
    assert c["rows"] == res.trajectory.t.size - 1 + 1
    assert c["active"] and c["max_abs_multiplier"] > 1e-8
    assert res.objective > free.objective and res.params["c"] > free.params["c"]
    assert np.max(np.abs(res.trajectory.x[:-1, wheel])) <= band * (1 + 1e-3)


def test_malformed_constraints_are_refused_by_name(knee4):
    prob, _ = knee4
    with pytest.raises(ConstraintError, match=r"no output or state 'damper_xx.force'; outputs: .*spring_lf"):
        prob.subject_to(lambda nlp: (nlp.output("damper_xx.force"), 0, 1), "typo").transcribe()
    with pytest.raises(ConstraintError, match=r"'twice' is given twice"):
        prob.subject_to(lambda nlp: (nlp.theta("c1f"), 0, 1), "twice").subject_to(lambda nlp: (nlp.theta("c1f"), 0, 1),
                                                                                   "twice")
    with pytest.raises(ConstraintError, match=r"own constraint 'loose': return \(expression, lower, upper\)"):
        prob.subject_to(lambda nlp: nlp.theta("c1f"), "loose").transcribe()
    with pytest.raises(ConstraintError, match=r"own constraint 'shape': a bound of 3 numbers for an expression of 1"):
        prob.subject_to(lambda nlp: (nlp.theta("c1f"), [0, 1, 2], None), "shape").transcribe()
    with pytest.raises(ConstraintError, match=r"no parameter 'c9f'"):
        prob.subject_to(lambda nlp: (nlp.theta("c9f"), 0, 1), "param").transcribe()
    with pytest.raises(ConstraintError, match=r"\(name, function\) pairs"):
        dataclasses.replace(prob, own_constraints=(("x", 3),))
