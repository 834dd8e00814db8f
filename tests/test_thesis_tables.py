"""Thesis Tables 4.2-4.5 reproduced from the raw `thesis` parameter set, every printed digit."""

import numpy as np
import pytest
from conftest import load_model


def _modes(name):
    return load_model(name, "thesis").modes()


def _same_up_to_sign(a, b, tol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return min(np.max(np.abs(a - b)), np.max(np.abs(a + b))) <= tol


def test_table_4_2_quarter_car():
    r = _modes("quarter_car_2dof")
    omega_sq = [m.omega_sq for m in r.modes]
    assert round(omega_sq[0], 1) == 54.5
    assert round(omega_sq[1], 1) == 4130.5
    assert [round(m.omega, 4) for m in r.modes] == [7.3805, 64.2692]
    shapes = r.shapes
    # printed: {1.0, 0.0921} and {0.01471, -1.0}
    assert _same_up_to_sign(np.round(shapes[:, 0], 4), [1.0, 0.0921], 0)
    # The printed 0.01471 contradicts the table's own omega^2: the first row of
    # (K - omega^2 M) u = 0 gives u1/u2 = k1/(k1 - omega_2^2 m1) = 0.014740 exactly.
    # We match the closed form to 1e-12 and the printed digits to their typo (3e-5).
    w2 = r.modes[1].omega_sq
    closed = 15000.0 / (15000.0 - w2 * 250.0)
    assert abs(closed) == pytest.approx(0.014740, abs=5e-7)
    assert _same_up_to_sign(shapes[:, 1], [closed, 1.0], 1e-12)
    assert _same_up_to_sign(shapes[:, 1], [0.01471, -1.0], 3.1e-5)
    assert [m.label for m in r.modes] == ["heave", "wheel hop"]


def test_table_4_3_roll_model():
    r = _modes("roll_2dof")
    assert [round(m.omega, 4) for m in r.modes] == [0.8088, 3.2554]
    assert _same_up_to_sign(r.shapes[:, 0], [0, -1], 1e-12)
    assert _same_up_to_sign(r.shapes[:, 1], [-1, 0], 1e-12)
    assert [m.label for m in r.modes] == ["roll", "heave"]


TABLE_4_4 = [
    (1.0051, [0.0000, 1.0000, -1.0000, -0.1220]),
    (4.4472, [-1.0000, -0.3521, -0.3521, 0.0000]),
    (19.4990, [0.0000, 1.0000, -1.0000, 0.0002]),
    (19.7599, [0.0848, -1.0000, -1.0000, 0.0000]),
]


def test_table_4_4_half_car():
    r = _modes("half_car_4dof")
    assert [round(m.omega, 4) for m in r.modes] == [w for w, _ in TABLE_4_4]
    for i, (_, shape) in enumerate(TABLE_4_4):
        # the thesis's 4DOF code measures roll right-side-up; ours lifts the left side
        thesis = np.array(shape) * np.array([1, 1, 1, -1])
        assert _same_up_to_sign(r.shapes[:, i], thesis, 1e-3), (i, r.shapes[:, i], thesis)


TABLE_4_5 = [
    (0.3892, [0.9981, -1.0000, -1.0000, 0.9981, -0.8139, -0.0000, -0.1769]),
    (1.1091, [-1.0000, -0.7662, 0.7662, 1.0000, -0.0000, -0.1883, 0.0000]),
    (4.9396, [0.2196, 0.1761, 0.1761, 0.2196, 1.0000, 0.0000, 0.0000]),
    (24.6694, [-0.0014, 1.0000, -1.0000, 0.0014, 0.0000, 0.0000, 0.0000]),
    (24.7129, [-0.0293, 1.0000, 1.0000, -0.0293, -0.0218, 0.0000, 0.0000]),
    (26.9172, [-1.0000, -0.0011, 0.0011, 1.0000, 0.0000, 0.0000, 0.0000]),
    (26.9862, [1.0000, 0.0216, 0.0216, 1.0000, -0.0253, 0.0000, 0.0000]),
]


def test_table_4_5_full_car():
    r = _modes("full_car_7dof")
    assert [round(m.omega, 4) for m in r.modes] == [w for w, _ in TABLE_4_5]
    for i, (_, shape) in enumerate(TABLE_4_5):
        assert _same_up_to_sign(r.shapes[:, i], shape, 1e-3), (i, r.shapes[:, i], shape)


@pytest.mark.parametrize("name", ["roll_2dof", "half_car_4dof", "full_car_7dof"])
def test_thesis_set_is_flagged_as_raw_units(name):
    m = load_model(name, "thesis")
    assert m.parameters.is_raw and not m.parameters.is_si
    assert m.modes().raw_units


def test_quarter_car_thesis_values_are_si_already():
    m = load_model("quarter_car_2dof", "thesis")
    assert m.parameters.is_si
    assert not m.modes().raw_units
