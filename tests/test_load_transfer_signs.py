"""Signs a driver can feel: in a steady left turn the outside (right) tyres carry the load and
the body rolls toward the outside; under braking the front carries it. Every bundled model with
a roll degree of freedom, with and without the knee damper, checked against the closed-form
steady-state load transfer where one exists."""

import numpy as np
import pytest

from damper_casadi import Model
from damper_casadi.simulate import initial_state

AY = 10.0  # m/s^2, to the left: a left turn
AX = -10.0  # m/s^2: braking

ROLL_MODELS = ["roll_2dof", "half_car_4dof", "full_car_7dof"]


def _steady(model, **inputs):
    names = model.dynamics.input_names
    u = np.array([inputs.get(n, 0.0) for n in names])
    x = initial_state(model, u0=u)
    y = np.array(model.dynamics.outputs(x, u, model.dynamics.parameter_vector(model.values))).ravel()
    out = dict(zip(model.dynamics.output_names, y))
    q = dict(zip([c.name for c in model.topology.coordinates], x[: len(model.topology.coordinates)]))
    return out, q


@pytest.mark.parametrize("name", ROLL_MODELS)
@pytest.mark.parametrize("options", [{}, {"damper": "knee"}])
def test_a_left_turn_loads_the_outside_tyres(name, options):
    model = Model.load(name, **options)
    still, _ = _steady(model)
    turn, q = _steady(model, ay=AY)
    assert turn["F_right"] > still["F_right"] > 0 and turn["F_left"] < still["F_left"]
    assert turn["dW"] > 0  # dW = F_right - F_left: the outside minus the inside
    # positive roll lifts the left side: a left turn rolls the body right side down
    assert q["roll"] > 0
    # the steady roll moment balance, whatever the springs: the load transfer times the half
    # track carries the weight times the CG height times a_y (the model's own roll moment)
    assert _transfer_moment(name, model.values, turn) == pytest.approx(_roll_moment(name, model.values, AY),
                                                                        rel=1e-6)


def _roll_moment(name, v, ay):
    masses = {"roll_2dof": lambda: v["Mb"], "half_car_4dof": lambda: v["Mb"] + 2 * v["m1"] + 2 * v["m2"],
              "full_car_7dof": lambda: v["Mb"] + 2 * v["mf"] + 2 * v["mr"]}
    return masses[name]() * v["h"] * ay


def _transfer_moment(name, v, y):
    if name == "full_car_7dof":
        return y["dW_front"] * v["tf"] / 2 + y["dW_rear"] * v["tr"] / 2
    return y["dW"] * v["L"]


def test_braking_loads_the_front():
    model = Model.load("full_car_7dof")
    still, _ = _steady(model)
    brake, q = _steady(model, ax=AX)
    front = brake["tyre_lf.load"] + brake["tyre_rf.load"]
    rear = brake["tyre_lr.load"] + brake["tyre_rr.load"]
    assert front > still["tyre_lf.load"] + still["tyre_rf.load"]
    assert rear < still["tyre_lr.load"] + still["tyre_rr.load"]
    assert q["pitch"] > 0  # positive pitch lowers the nose
