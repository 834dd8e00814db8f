"""#24 item 4: the linear model handed to python-control (the optional [control] extra; the
test extra installs it)."""

import numpy as np
import pytest

control = pytest.importorskip("control")

from damper_casadi import DamperCasadiError  # noqa: E402
from damper_casadi.analysis.linear import state_space  # noqa: E402
from damper_casadi.analysis.random_road import frequency_response  # noqa: E402
from damper_casadi.catalog import Model  # noqa: E402


@pytest.mark.parametrize("name, out, road", [("quarter_car_2dof", "tyre", "y"), ("full_car_7dof", "tyre_lf", "road_lf")])
def test_a_python_control_system_has_the_names_and_the_bode_magnitude_of_ours(name, out, road):
    m = Model.load(name)
    ss = state_space(m, dict(m.values))
    sys_ = ss.to_control(name)
    assert sys_.nstates == ss.A.shape[0] and sys_.name == name
    assert sys_.state_labels == [n.replace(".", "_") for n in ss.state_names]
    assert road in sys_.input_labels and f"{out}_load" in sys_.output_labels
    fr = frequency_response(m, outputs=(f"{out}.dynamic_load",))
    j = fr.input_names.index(road)
    resp = control.frequency_response(sys_[f"{out}_load", road], 2 * np.pi * fr.freq_hz)
    np.testing.assert_allclose(np.abs(resp.complex).ravel(), np.abs(fr.H[:, 0, j]), rtol=1e-9)
    # a static check python-control computes itself: lifting every wheel's road by the same
    # height lifts the car and loads no tyre (one corner alone warps a four-wheeled car)
    roads = [r for r in fr.input_names]
    dc = sum(control.dcgain(sys_[f"{out}_load", r]) for r in roads)
    assert abs(dc) < 1e-6 * float(np.max(np.abs(fr.H[:, 0, j])))


def test_without_python_control_the_error_says_what_to_install(monkeypatch):
    import sys

    m = Model.load("quarter_car_2dof")
    ss = state_space(m, dict(m.values))
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(DamperCasadiError, match=r"needs python-control: pip install 'damper-casadi\[control\]'"):
        ss.to_control()
