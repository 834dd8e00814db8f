"""Symbolically derived M, C, K against the thesis's printed matrices and hand derivations."""

import numpy as np
import pytest
import sympy as sp
from conftest import load_model

from damper_casadi.symbolic import (
    Body,
    Coordinate,
    Damper,
    Gravity,
    Inerter,
    LinearDamperLaw,
    Spring,
    Topology,
    Tyre,
    derive,
    symbol,
    symbols,
)


def _zero(mat):
    return sp.simplify(sp.Matrix(mat)) == sp.zeros(*sp.Matrix(mat).shape)


def test_quarter_car_matches_eq_4_2():
    lm = load_model("quarter_car_2dof", "thesis").eom.linearise()
    m1, m2, k1, k2, c = symbols("m1 m2 k1 k2 c")
    assert _zero(lm.M - sp.Matrix([[m1, 0], [0, m2]]))
    assert _zero(lm.C - sp.Matrix([[c, -c], [-c, c]]))
    assert _zero(lm.K - sp.Matrix([[k1, -k1], [-k1, k1 + k2]]))
    assert _zero(lm.B - sp.Matrix([[0], [k2]]))  # f = (0, k2 y)


def test_roll_model_matches_eq_4_4_with_inerters():
    lm = load_model("roll_2dof", "thesis").eom.linearise()
    Mb, Ixx, k, c, b, L, h = symbols("Mb Ixx k c b L h")
    assert _zero(lm.M - sp.Matrix([[Mb + 4 * b, 0], [0, 4 * b * L**2 + Ixx]]))
    assert _zero(lm.C - sp.Matrix([[4 * c, 0], [0, 4 * c * L**2]]))
    assert _zero(lm.K - sp.Matrix([[4 * k, 0], [0, 4 * k * L**2]]))
    # f = (0, T(t)) with T = Mb*h*ay: a left turn (ay > 0) rolls the body right side down
    assert _zero(lm.B - sp.Matrix([[0], [Mb * h]]))


def test_half_car_matches_eq_4_6():
    lm = load_model("half_car_4dof", "thesis").eom.linearise()
    Mb, Ixx, m1, m2, k, kt, c, b, L = symbols("Mb Ixx m1 m2 k kt c b L")
    # Eq. 4.6 with the thesis's 4DOF roll sign (right side up): flip roll to compare.
    S = sp.diag(1, 1, 1, -1)
    M = sp.Matrix([
        [4 * b + Mb, -2 * b, -2 * b, 0],
        [-2 * b, 2 * b + 2 * m1, 0, 2 * b * L],
        [-2 * b, 0, 2 * b + 2 * m2, -2 * b * L],
        [0, 2 * b * L, -2 * b * L, 4 * b * L**2 + Ixx],
    ])
    C = sp.Matrix([
        [4 * c, -2 * c, -2 * c, 0],
        [-2 * c, 2 * c, 0, 2 * c * L],
        [-2 * c, 0, 2 * c, -2 * c * L],
        [0, 2 * c * L, -2 * c * L, 4 * c * L**2],
    ])
    # Eq. 4.6 prints K(4,4) = 4 k_r L_r^2; the Appendix A code that produced Table 4.4
    # has -2*kl*Ll^2 - 2*kr*Lr^2, i.e. 4 k L^2 for the symmetric car. That is what we derive.
    K = sp.Matrix([
        [4 * k, -2 * k, -2 * k, 0],
        [-2 * k, 2 * k + 2 * kt, 0, 2 * k * L],
        [-2 * k, 0, 2 * k + 2 * kt, -2 * k * L],
        [0, 2 * k * L, -2 * k * L, 4 * k * L**2],
    ])
    assert _zero(S * lm.M * S - M)
    assert _zero(S * lm.C * S - C)
    assert _zero(S * lm.K * S - K)
    # f = (0, 2 kt q1, 2 kt q2, T)
    assert _zero(lm.B[:, :2] - sp.Matrix([[0, 0], [2 * kt, 0], [0, 2 * kt], [0, 0]]))


def _appendix_a_7dof(sym):
    """The Appendix A mass and stiffness matrices, transcribed (they are negated there)."""
    bf, br, mf, mr, tf, tr, Lf, Lr, Mb, Ixx, Iyy, kf, kr, kt = sym
    K = sp.Matrix([
        [-kf - kt, 0, 0, 0, kf, kf * tf / 2, -kf * Lf],
        [0, -kr - kt, 0, 0, kr, kr * tr / 2, kr * Lr],
        [0, 0, -kr - kt, 0, kr, -kr * tr / 2, kr * Lr],
        [0, 0, 0, -kf - kt, kf, -kf * tf / 2, -kf * Lf],
        [kf, kr, kr, kf, -kf - kr - kf - kr, -kf * tf / 2 - kr * tr / 2 + kf * tf / 2 + kr * tr / 2,
         kf * Lf + kf * Lf - kr * Lr - kr * Lr],
        [kf * tf / 2, kr * tr / 2, -kr * tr / 2, -kf * tf / 2, -kf * tf / 2 - kr * tr / 2 + kf * tf / 2 + kr * tr / 2,
         -kf * (tf / 2) ** 2 - kr * (tr / 2) ** 2 - kf * (tf / 2) ** 2 - kr * (tr / 2) ** 2,
         kf * Lf * tf / 2 - kr * tr / 2 * Lr - kf * Lf * tf / 2 + kr * Lr * tr / 2],
        [-kf * Lf, kr * Lr, kr * Lr, -kf * Lf, kf * Lf + kf * Lf - kr * Lr - kr * Lr,
         kf * Lf * tf / 2 - kr * tr / 2 * Lr - kf * Lf * tf / 2 + kr * Lr * tr / 2,
         -kf * Lf**2 - kf * Lf**2 - kr * Lr**2 - kr * Lr**2],
    ])
    # Two entries of the printed M are typos (the matrix is not symmetric as printed):
    # M(6,3) reads -br*L*tr/2 and M(6,5) reads -bf*tf/2-br*tr+bf*tf/2+br*tr/2; their
    # transposes M(3,6) = -br*tr/2 and M(5,6) = 0 are used here.
    M = sp.Matrix([
        [-bf - mf, 0, 0, 0, bf, bf * tf / 2, -bf * Lf],
        [0, -br - mr, 0, 0, br, br * tr / 2, br * Lr],
        [0, 0, -br - mr, 0, br, -br * tr / 2, br * Lr],
        [0, 0, 0, -bf - mf, bf, -bf * tf / 2, -bf * Lf],
        [bf, br, br, bf, -bf - br - bf - br - Mb, -bf * tf / 2 - br * tr / 2 + bf * tf / 2 + br * tr / 2,
         bf * Lf + bf * Lf - br * Lr - br * Lr],
        [bf * tf / 2, br * tr / 2, -br * tr / 2, -bf * tf / 2, 0,
         -Ixx - bf * (tf / 2) ** 2 - br * (tr / 2) ** 2 - bf * (tf / 2) ** 2 - br * (tr / 2) ** 2,
         bf * Lf * tf / 2 - br * tr / 2 * Lr - bf * Lf * tf / 2 + br * Lr * tr / 2],
        [-bf * Lf, br * Lr, br * Lr, -bf * Lf, bf * Lf + bf * Lf - br * Lr - br * Lr,
         bf * Lf * tf / 2 - br * tr / 2 * Lr - bf * Lf * tf / 2 + br * Lr * tr / 2,
         -Iyy - bf * Lf**2 - bf * Lf**2 - br * Lr**2 - br * Lr**2],
    ])
    return -M, -K


def test_full_car_matches_appendix_a_term_by_term():
    sym = symbols("bf br mf mr tf tr Lf Lr Mb Ixx Iyy kf kr kt")
    M_ref, K_ref = _appendix_a_7dof(sym)
    lm = load_model("full_car_7dof", "thesis").eom.linearise()
    for i in range(7):
        for j in range(7):
            assert sp.expand(lm.K[i, j] - K_ref[i, j]) == 0, ("K", i, j)
            assert sp.expand(lm.M[i, j] - M_ref[i, j]) == 0, ("M", i, j)
    # inertances do enter M
    bf, br = sym[:2]
    assert lm.M[0, 0].has(bf) and lm.M[1, 1].has(br) and lm.M[4, 4].has(bf)
    # damping has the stiffness's structure with cf, cr
    cf, cr, kf, kr, kt = symbols("cf cr kf kr kt")
    C_ref = K_ref.subs({kt: 0}).subs({kf: cf, kr: cr}, simultaneous=True)
    assert _zero(lm.C - C_ref)


def test_full_car_without_inerters_has_plain_mass_matrix():
    lm = load_model("full_car_7dof", "thesis", inerters=False).eom.linearise()
    mf, mr, Mb, Ixx, Iyy = symbols("mf mr Mb Ixx Iyy")
    assert _zero(lm.M - sp.diag(mf, mr, mr, mf, Mb, Ixx, Iyy))


def test_knee_damper_linearises_to_low_speed_slope():
    lm = load_model("full_car_7dof", "thesis", damper="knee").eom.linearise()
    lin = load_model("full_car_7dof", "thesis").eom.linearise()
    cf, cr, c1f, c1r = symbols("cf cr c1f c1r")
    assert _zero(lm.C - lin.C.subs({cf: c1f, cr: c1r}, simultaneous=True))


# --- topologies that are not among the four, built with the public API ------------


def test_quarter_car_with_parallel_inerter_by_hand():
    ms, mu, k, kt, c, b, g = symbols("ms mu k kt c b g")
    zs = Coordinate("zs", role="heave")
    zu = Coordinate("zu", role="wheel")
    top = Topology(
        "quarter_inerter",
        coordinates=(zs, zu),
        inputs=("road",),
        bodies=(Body("sprung", ms, zs), Body("unsprung", mu, zu)),
        elements=(
            Spring("spring", zs, zu, k),
            Damper("damper", zs, zu, LinearDamperLaw(c)),
            Inerter("inerter", zs, zu, b),
            Tyre("tyre", zu, symbol("road"), kt),
        ),
        gravity=Gravity(g),
    )
    eom = derive(top)
    # by hand: ms zs'' = -k(zs-zu) - c(zs'-zu') - b(zs''-zu'') - ms g
    #          mu zu'' =  k(zs-zu) + c(zs'-zu') + b(zs''-zu'') + kt(road-zu) - mu g
    assert _zero(eom.M - sp.Matrix([[ms + b, -b], [-b, mu + b]]))
    zs_, zu_, zsd, zud, road = symbols("zs zu zs_dot zu_dot road")
    F = sp.Matrix([
        -k * (zs_ - zu_) - c * (zsd - zud) - ms * g,
        k * (zs_ - zu_) + c * (zsd - zud) + kt * (road - zu_) - mu * g,
    ])
    assert _zero(eom.F - F)
    # the inerter force output uses the accelerations
    zsdd, zudd = symbols("zs_ddot zu_ddot")
    assert sp.expand(eom.output("inerter.force").expr - b * (zsdd - zudd)) == 0


def test_three_mass_chain_by_hand():
    m1, m2, m3, k1, k2, k3, c2 = symbols("m1 m2 m3 k1 k2 k3 c2")
    x = [Coordinate(f"x{i}") for i in (1, 2, 3)]
    top = Topology(
        "chain3",
        coordinates=x,
        bodies=[Body(f"m{i + 1}", s, x[i]) for i, s in enumerate((m1, m2, m3))],
        elements=[
            Spring("ground_spring", x[0], 0, k1),
            Spring("s12", x[1], x[0], k2),
            Damper("d12", x[1], x[0], LinearDamperLaw(c2)),
            Spring("s23", x[2], x[1], k3),
        ],
    )
    lm = derive(top).linearise()
    assert _zero(lm.M - sp.diag(m1, m2, m3))
    assert _zero(lm.K - sp.Matrix([[k1 + k2, -k2, 0], [-k2, k2 + k3, -k3], [0, -k3, k3]]))
    assert _zero(lm.C - sp.Matrix([[c2, -c2, 0], [-c2, c2, 0], [0, 0, 0]]))


def test_exact_angles_give_centrifugal_free_but_nonlinear_forcing():
    m = load_model("roll_2dof", "unm_fsae_2007", exact_angles=True)
    F = m.eom.F
    assert any(e.has(sp.sin) or e.has(sp.cos) for e in F)
    # linearised about equilibrium it equals the small-angle model
    lin_exact = m.linear
    lin_small = load_model("roll_2dof", "unm_fsae_2007").linear
    np.testing.assert_allclose(lin_exact.K, lin_small.K, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lin_exact.M, lin_small.M, rtol=1e-12)
    with pytest.raises(Exception, match="nonlinear"):
        m.eom.linearise()
