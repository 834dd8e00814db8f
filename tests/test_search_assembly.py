"""The screen's assembled linear car (:mod:`damper_casadi.studies.search_assembly`) against the
one derived from each candidate's own equations of motion."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from damper_casadi.studies.search_file import load_search
from damper_casadi.studies.search_screen import Screen, candidate_model, candidate_screen, screen_values


def _pair(spec, label):
    linear, values = screen_values(spec)
    cand = next(c for c in spec.candidates() if c.label == label)
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    bounds = spec.free_of(cand, model)
    built = candidate_screen(spec, cand, model, list(bounds), spec.measure, linear, values, spec.weighting)
    derived = Screen(model, spec.measure, spec.road_class, spec.speed, list(bounds), weighting=spec.weighting)
    return built, derived, bounds


def _compare(built, derived, bounds, rel):
    assert built.assembled and not derived.assembled
    rng = np.random.default_rng(3)
    done = 0
    for _ in range(20):
        v = {n: math.exp(rng.uniform(math.log(max(lo, hi * 1e-4)), math.log(hi))) for n, (lo, hi) in bounds.items()}
        Jd, gd = derived.evaluate(v)
        Ja, ga = built.evaluate(v)
        if not math.isfinite(Jd):
            assert not math.isfinite(Ja)
            continue
        assert Ja == pytest.approx(Jd, rel=rel)
        # the gradients to 1e-5 of the largest (one of a reduced ideal strut at an ill-conditioned
        # point differed by 4e-6; the screen's own check against differences is 1e-5)
        assert np.max(np.abs(ga - gd)) <= 1e-5 * np.max(np.abs(gd))
        (Ab, Bb, Cb, Db), (Ad, Bd, Cd, Dd) = built.matrices(v), derived.matrices(v)
        rows = [derived.output_names.index(nm) for nm in built.output_names]   # the assembled car's outputs
        assert len(rows) >= 2
        for a, d in ((Ab, Ad), (Bb, Bd), (Cb, Cd[rows]), (Db, Dd[rows])):
            assert np.allclose(a, d, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(d)))))
        Ma, Ka = built.mass_stiffness(v)
        Md, Kd = derived.mass_stiffness(v)
        assert np.allclose(Ma, Md) and np.allclose(Ka, Kd)
        done += 1
        if done == 3:
            break
    assert done == 3


@pytest.mark.parametrize("label", ["((c1|k1)-b1-c2-k2)|b2", "((b1|k1)-b2)|(c1-k2)|c2", "(b1-c1)|(b2-k1)|(c2-k2)"])
def test_the_assembled_quarter_car_is_the_derived_one(label):
    """Three 2-2-2 struts (nodes between the car's coordinates in the derived order, two
    dampers, inerters and springs each): the measure, its gradient, the state space and the
    modes' M and K equal the derived ones."""
    spec = load_search("smith_wang_quarter", budget="2,2,2", screen_only=True)
    _compare(*_pair(spec, label), rel=1e-10)


def test_the_assembled_ideal_quarter_car_is_the_derived_one():
    """Node mass 0: the reduction of a singular mass matrix works on the assembled matrices."""
    spec = load_search("smith_wang_quarter", budget="1,1,1", screen_only=True, node_mass="0 kg")
    for label in ("b-c-k1", "(b-k1)|c", "(c|k1)-b"):
        _compare(*_pair(spec, label), rel=1e-10)


@pytest.mark.parametrize("label", ["both: (c-k1)|b", "heave both: (b|c)-k1", "front: (b-k1)|c"])
def test_the_assembled_full_car_is_the_derived_one(label):
    """The full car: struts at the four corners (the conventional dampers taken out), a heave
    element between the axle's mean corner and mean wheel (the dampers kept)."""
    spec = load_search("full7_grip_struts", screen_only=True, networks="c,(c-k1)|b,(b|c)-k1,(b-k1)|c")
    spec = dataclasses.replace(spec, places=("both", "heave_both", "front"))
    _compare(*_pair(spec, label), rel=1e-7)


def test_a_body_of_exact_angles_is_derived_not_assembled():
    """With exact angles a corner's height is nonlinear in roll and pitch: the assembly would
    not be exact, so the candidate is derived."""
    spec = load_search("full7_grip_struts", screen_only=True, networks="c,b|c")
    spec = dataclasses.replace(spec, options={**spec.options, "exact_angles": True}, places=("both",))
    built, _, _ = _pair(spec, "both: b|c")
    assert not built.assembled


def test_a_left_and_right_strut_node_moving_together_is_named_as_a_pair():
    """The full car's strut nodes at both corners of an axle move together (in phase or against
    each other): each such mode is named for the pair, as the wheel pairs are, not twice for one
    corner's node (it was "node1_lf 9.88 Hz, node1_lf 9.88 Hz")."""
    from damper_casadi.studies.search_screen import _screen_modes

    spec = load_search("full7_grip_struts", screen_only=True, networks="c,(b|c)-k1")
    spec = dataclasses.replace(spec, places=("both",))
    built, _, bounds = _pair(spec, "both: (b|c)-k1")
    v = {n: math.sqrt(lo * hi) if lo > 0 else hi / 10 for n, (lo, hi) in bounds.items()}
    labels = [m["label"] for m in _screen_modes(built, v)]
    assert len(labels) == len(set(labels)) == 11
    for axle in ("front", "rear"):
        assert f"node1 {axle}, in phase" in labels and f"node1 {axle}, out of phase (left vs right)" in labels
