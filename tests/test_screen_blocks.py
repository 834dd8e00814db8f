"""The screen's covariance of a large car by its structure (damper_casadi.studies.screen_blocks):
the road's block solved once, the car's mirror halves each from its own Schur form; against
Bartels-Stewart on the whole augmented system, on a synthetic mirror-symmetric car and on the
full car's candidates."""

import numpy as np
import pytest
import scipy.linalg

from damper_casadi.analysis.random_road import road_mirror, road_subsystem
from damper_casadi.studies.screen_blocks import (
    BlockCovariance,
    coordinate_mirror,
    is_mirror_invariant,
    mirror_halves,
    signed_permutation,
    state_mirror,
)


def _symmetric_car(asymmetry=0.0):
    """A stable two-sided car ``[q; v]`` of coordinates zl, zr, roll, Z (zl/zr a pair, roll
    changing sign), springs and dampers to ground and between the sides, masses alike left
    and right (``asymmetry``: the right side's spring stiffer by that fraction)."""
    names = ["zl_lf", "zl_rf", "roll", "Z"]
    # a symmetric stiffness by a mirror-invariant construction: K = S^T diag(k) S over the
    # elements (left spring, right spring, left strut to body, right strut to body)
    e = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, -0.6, -1], [0, 1, 0.6, -1]], float)
    k = np.array([2e5, 2e5 * (1 + asymmetry), 3e4, 3e4])
    c = np.array([50.0, 50.0, 1500.0, 1500.0])
    K, C = e.T @ np.diag(k) @ e, e.T @ np.diag(c) @ e
    M = np.diag([20.0, 20.0, 60.0, 250.0])
    n = 4
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    Bu = np.zeros((2 * n, 2))           # road heights under the two wheels, through the tyres
    Bu[n + 0, 0] = k[0] / M[0, 0]
    Bu[n + 1, 1] = k[1] / M[1, 1]
    return names, M, K, A, Bu, k


def _whole(Aa, G, Ca, W):
    P = scipy.linalg.solve_continuous_lyapunov(Aa, -W * G @ G.T)
    Q = scipy.linalg.solve_continuous_lyapunov(Aa.T, -Ca.T @ Ca)
    return float(np.trace(Ca @ P @ Ca.T)), P, Q


ROAD = ["road_lf", "road_rf"]


def _on_the_road(A, Bu):
    """``(Aa, G, E, Ar, Gr, Cr)``: the car driven by two independent tracks through ``Bu``."""
    nx = A.shape[0]
    Ar, Gr, Cr, _ = road_subsystem(ROAD, 0.5, "independent")
    E = Bu @ Cr
    Aa = np.block([[A, E], [np.zeros((Ar.shape[0], nx)), Ar]])
    return Aa, np.vstack([np.zeros((nx, Gr.shape[1])), Gr]), E, Ar, Gr, Cr


def _tyre_loads(asymmetry):
    """The two-sided car on its two tracks with the measure of the two tyres' dynamic loads
    ``k (z - road)``: ``(names, K, A, Bu, Aa, G, E, Ar, Gr, Cr, Ca)``."""
    names, M, K, A, Bu, k = _symmetric_car(asymmetry)
    nx = A.shape[0]
    Aa, G, E, Ar, Gr, Cr = _on_the_road(A, Bu)
    Ca = np.zeros((2, nx + Ar.shape[0]))
    Ca[0, 0], Ca[1, 1] = k[0], k[1]
    Ca[:, nx:] = -np.diag(k[:2]) @ Cr
    return names, K, A, Bu, Aa, G, E, Ar, Gr, Cr, Ca


def _mirror(names, K, nx, nr):
    car = state_mirror(*coordinate_mirror(names, K))
    return scipy.linalg.block_diag(car, signed_permutation(*road_mirror(ROAD, "independent", nr)))


@pytest.mark.parametrize("asymmetry", [0.0, 0.3])
def test_the_covariance_by_blocks_and_mirror_halves_is_the_whole_systems(asymmetry):
    """A two-sided car on two independent tracks: the measure and the gradient's weights (the car's
    rows of 2 Q P, and 2 Ca P) equal Bartels-Stewart's on the whole augmented system to 1e-9; a symmetric car is
    split in two halves (heave and roll), an asymmetric one is solved whole (the mirror's
    check refuses it), both right."""
    names, K, A, Bu, Aa, G, E, Ar, Gr, Cr, Ca = _tyre_loads(asymmetry)
    nx, nr = A.shape[0], Ar.shape[0]
    W = 3e-4
    J, P, Q = _whole(Aa, G, Ca, W)
    assert list(coordinate_mirror(names, K)[1]) == [1, 1, -1, 1]   # roll changes sign, heave does not
    bc = BlockCovariance(Ar, Gr, W, nx, _mirror(names, K, nx, nr), Aa, G @ G.T, Ca.T @ Ca)
    assert (bc.mirror is not None) == (asymmetry == 0.0)
    Jb, (W1, W2, Y1, Y2) = bc.solve(A, E, G[:nx], Ca[:, :nx], Ca[:, nx:])
    assert Jb == pytest.approx(J, rel=1e-9)
    QP, CP = 2 * (Q @ P)[:nx], 2 * Ca @ P     # the gradient's weights, from the whole solve
    for got, ref in ((W1, QP[:, :nx]), (W2, QP[:, nx:]), (Y1, CP[:, :nx]), (Y2, CP[:, nx:])):
        assert np.max(np.abs(got - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_a_split_car_whose_evaluation_breaks_the_mirror_is_solved_whole():
    """The mirror is found at the first point; an evaluation whose state matrix is not its own
    image (one side's spring changed) is solved whole, and is right."""
    names, M, K, A, Bu, k = _symmetric_car()
    nx = A.shape[0]
    Aa, G, E, Ar, Gr, Cr = _on_the_road(A, Bu)
    Ca = np.hstack([np.eye(nx)[:2], -Cr])
    bc = BlockCovariance(Ar, Gr, 1.0, nx, _mirror(names, K, nx, Ar.shape[0]), Aa, G @ G.T, Ca.T @ Ca)
    assert bc.mirror is not None
    _, _, _, A2, Bu2, _ = _symmetric_car(asymmetry=0.5)
    Aa2, _, E2, _, _, _ = _on_the_road(A2, Bu2)
    J, _, _ = _whole(Aa2, G, Ca, 1.0)
    assert bc.solve(A2, E2, G[:nx], Ca[:, :nx], Ca[:, nx:], gradient=False)[0] == pytest.approx(J, rel=1e-9)


def test_the_tracks_road_is_its_own_mirror_image():
    """The two-track road (common heights, a left-right difference, a Pade delay per track) is
    exactly invariant under its mirror: the difference changes sign, the delays trade places."""
    from types import SimpleNamespace

    inputs = ["road_lf", "road_lr", "road_rr", "road_rf"]
    model = SimpleNamespace(values={"Lf": 0.8, "Lr": 0.73, "tf": 1.27, "tr": 1.22}, name="car")
    Ar, Gr, Cr, _ = road_subsystem(inputs, 1e-4, "tracks", model, 15.0, "B")
    R = signed_permutation(*road_mirror(inputs, "tracks", Ar.shape[0]))
    assert is_mirror_invariant(R, Ar, Gr @ Gr.T)
    # the heights trade places left for right: Pi Cr = Cr R
    Pi = np.zeros((4, 4))
    for i, j in ((0, 3), (1, 2), (2, 1), (3, 0)):
        Pi[i, j] = 1.0
    assert np.allclose(Pi @ Cr, Cr @ R, atol=1e-14)
    halves = mirror_halves(R)
    assert [h.shape[1] for h in halves] == [3 + (Ar.shape[0] - 4) // 2, 1 + (Ar.shape[0] - 4) // 2]


def test_the_full_cars_screen_by_halves_equals_the_whole_solve():
    """Full-car candidates of a 2-2-2 budget (node masses, and a velocity-only node the screen
    reduces): the screen's value and gradient by blocks and mirror halves against
    Bartels-Stewart on the whole augmented system, at three points each (every mode damped
    more than 1e-3)."""
    from damper_casadi.studies import search_screen as ss
    from damper_casadi.studies.search_file import load_search, searches_dir

    spec = load_search(searches_dir() / "full7_grip_struts.toml", networks="c,((c1|k1)-c2)|b,((b-c1)|c2)-k1",
                       screen_only=True)
    linear, values = ss.screen_values(spec)
    rng = np.random.default_rng(0)
    seen = 0
    for cand in spec.candidates():
        if cand.conventional or cand.arb or not any(o.startswith("strut") for o, _ in cand.options):
            continue
        model, _ = ss.candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
        bounds = spec.free_of(cand, model)
        sc = ss.candidate_screen(spec, cand, model, list(bounds), spec.measure, linear, values, spec.weighting)
        assert sc.nx > ss.KRONECKER_MAX_STATES
        tried = 0
        for _ in range(30):
            # points about the middle of each box (a mode damped less than 1e-3 makes every
            # solve, the whole one too, lose digits with the conditioning: not a test of splitting)
            v = {n: float(np.sqrt(max(lo, hi * 1e-2) * hi) * np.exp(rng.uniform(-1.0, 1.0)))
                 for n, (lo, hi) in bounds.items()}
            ev = np.linalg.eigvals(sc.at(v)[0])
            if np.min(-ev.real / np.abs(ev)) < 1e-3:
                continue
            tried += 1
            if tried > 3:
                break
            sc.lyapunov = "auto"
            J, g = sc.evaluate(v)
            sc.lyapunov = "schur"
            Jw, gw = sc.evaluate(v)
            if not np.isfinite(Jw):
                assert not np.isfinite(J)
                continue
            assert J == pytest.approx(Jw, rel=1e-7)
            assert np.max(np.abs(g - gw)) <= 1e-5 * np.max(np.abs(gw))
            seen += 1
        assert sc._blocks is not None and sc._blocks.mirror is not None, cand.label
    assert seen >= 6


def test_a_reduced_car_whose_positions_mix_coordinates_is_split_too():
    """A strut whose velocity-only node leaves the reduced positions as mixtures of coordinates
    (``((b-k1)|c1)-c2``: ``Rq``'s columns are not coordinates): the mirror is carried into the
    reduced states (``Rq^T Rm Rq``) and the screen by halves equals the whole solve."""
    from damper_casadi.studies import search_screen as ss
    from damper_casadi.studies.search_file import load_search, searches_dir

    spec = load_search(searches_dir() / "full7_grip_struts.toml", networks="c,((b-k1)|c1)-c2", screen_only=True)
    linear, values = ss.screen_values(spec)
    cand = next(c for c in spec.candidates() if c.label == "both: ((b-k1)|c1)-c2")
    model, _ = ss.candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    bounds = spec.free_of(cand, model)
    sc = ss.candidate_screen(spec, cand, model, list(bounds), spec.measure, linear, values, spec.weighting)
    red = sc.reduction
    assert red is not None and any(np.count_nonzero(np.abs(red.Rq[:, k]) > 1e-12) > 1 for k in range(red.Rq.shape[1]))
    v = {n: float(np.sqrt(max(lo, hi * 1e-2) * hi)) for n, (lo, hi) in bounds.items()}
    J, g = sc.evaluate(v)
    assert sc._blocks.mirror is not None
    sc.lyapunov = "schur"
    Jw, gw = sc.evaluate(v)
    assert J == pytest.approx(Jw, rel=1e-7)
    assert np.max(np.abs(g - gw)) <= 1e-5 * np.max(np.abs(gw))


@pytest.mark.needs_cc
@pytest.mark.parametrize("asymmetry", [0.0, 0.3])
def test_the_compiled_kernel_is_the_numpy_arithmetic(asymmetry):
    """The screen's evaluation in C (damper_casadi/compiled/drivers/screen_kernel.c: dgees and
    dgemm through SciPy's pointers, its own quasi-triangular Sylvester solver) equals the NumPy
    arithmetic to 1e-12 on the two-sided car, split (symmetric) and whole (asymmetric), and an
    evaluation that breaks the mirror is solved whole by it too; it is built wherever a C
    compiler is (without one the screen keeps the NumPy arithmetic, and this test is skipped)."""
    from damper_casadi.compiled.screen_kernel import kernel

    assert kernel() is not None   # (a C compiler is here: the kernel must build and load)
    names, K, A, Bu, Aa, G, E, Ar, Gr, Cr, Ca = _tyre_loads(asymmetry)
    nx, nr = A.shape[0], Ar.shape[0]
    bc = BlockCovariance(Ar, Gr, 3e-4, nx, _mirror(names, K, nx, nr), Aa, G @ G.T, Ca.T @ Ca)
    assert bc._kernel is not None
    # the whole evaluation (the blocks formed from the road offset X, the weights taken back
    # through it) against the same formulas in NumPy, at the first point and at one whose A
    # breaks the mirror (solved whole by the kernel too)
    rng = np.random.default_rng(1)
    X = 1e-2 * rng.standard_normal((nx, nr))
    Dm = rng.standard_normal((2, Bu.shape[1]))
    m = 1.5
    C1 = Ca[:, :nx] / m
    _, _, _, A2, Bu2, _ = _symmetric_car(asymmetry=0.5)
    for a, b in ((A, Bu), (A2, Bu2)):
        J, Mx, Ym = bc.evaluate(a, b, X, Ca[:, :nx], Dm, Cr, Ar, Gr, m)
        blocks = (a, b @ Cr - a @ X + X @ Ar, X @ Gr, C1, (Dm @ Cr) / m - C1 @ X)
        Jn, (W1, W2, Y1, Y2) = bc.solve(*blocks)   # (solve() is the NumPy arithmetic)
        assert J == pytest.approx(Jn, rel=1e-12)
        for got, ref in ((Mx, np.hstack([W1 - W2 @ X.T, W2])), (Ym, np.hstack([Y1 - Y2 @ X.T, Y2]) / m)):
            assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
        assert bc.evaluate(a, b, X, Ca[:, :nx], Dm, Cr, Ar, Gr, m, gradient=False)[0] == pytest.approx(Jn, rel=1e-12)
    assert bc.evaluate(-A, Bu, X, Ca[:, :nx], Dm, Cr, Ar, Gr, m) == (float("inf"), None, None)   # not stable
