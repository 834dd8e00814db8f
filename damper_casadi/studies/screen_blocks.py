"""Topology search, the screen's covariance of a large car by its structure: the road drives the
car and not back (the augmented state matrix is block triangular), and a car whose left and
right are mirror images, on a road whose two tracks are alike, splits into a symmetric and an
antisymmetric half (heave and pitch; roll and warp) that no covariance couples.

:class:`BlockCovariance` solves, for ``Aa = [[A, E], [0, Ar]]`` driven by white noise of intensity
``W`` through ``G = [G1; G2]``, the covariance ``Aa P + P Aa^T = -W G G^T`` and the adjoint
``Aa^T Q + Q Aa = -Ca^T Ca`` blocks the gradient needs, from one real Schur form of each half's
``A``: the road's own covariance ``P22`` and Schur form are the same at every candidate value,
so they are computed once. On the full car with three nodes a strut (34 car and 16 road states)
that is two Schur forms of 17 states where Bartels-Stewart on the whole took one of 50.
"""

from __future__ import annotations

import numpy as np

from damper_casadi.errors import DamperCasadiError

#: a mirror symmetry is used while every matrix it should leave alike differs from its mirror
#: image by at most this fraction of its largest entry (else that evaluation is solved whole)
MIRROR_TOL = 1e-12


def sylvester(T1, U1, T2, U2, adjoint: bool = False):
    """A solver of ``A1 X + X A2^T = R`` (``adjoint``: ``A1^T X + X A2 = R``) from the real Schur
    forms ``A1 = U1 T1 U1^T`` and ``A2 = U2 T2 U2^T`` (LAPACK ``dtrsyl``)."""
    return lambda R: U1 @ _trsyl(T1, T2, U1.T @ R @ U2, adjoint) @ U2.T


def refined(R, At, solve, symmetric: bool) -> np.ndarray:
    """``X`` with ``At X + X At^T = R``: two solves by ``solve``, each of the residual left by the
    last (symmetrised where the solution is symmetric)."""
    X = np.zeros_like(R)
    for _ in range(2):
        res = R - (At @ X + X @ At.T)
        X = X + solve(res)
        if symmetric:
            X = (X + X.T) / 2
    return X


# --- mirror symmetry -----------------------------------------------------------------------

_CORNERS = {"lf": "rf", "rf": "lf", "lr": "rr", "rr": "lr"}


def mirror_name(name: str) -> str:
    """``name`` with its corner suffix mirrored (``zlf`` -> ``zrf``, ``node2_lr`` -> ``node2_rr``,
    ``road_rf`` -> ``road_lf``); a name without one is its own mirror (``Z``, ``roll``)."""
    tail = name[-2:]
    return name[:-2] + _CORNERS[tail] if tail in _CORNERS and len(name) > 2 else name


def coordinate_mirror(names: list[str], K: np.ndarray):
    """``(perm, sign)`` of the coordinates ``names`` under the left-right mirror (coordinate ``i``
    of the image is ``sign[i]`` times coordinate ``perm[i]``), or None where a name's mirror is
    missing or nothing is mirrored. A coordinate that is its own mirror keeps or changes sign as
    its stiffness coupling ``K`` to a mirrored pair says (the roll angle changes sign, heave and
    pitch do not)."""
    n = len(names)
    where = {nm: i for i, nm in enumerate(names)}
    try:
        perm = [where[mirror_name(nm)] for nm in names]
    except KeyError:
        return None
    if perm == list(range(n)):
        return None
    sign = np.ones(n)
    for i in (i for i in range(n) if perm[i] == i):
        for j in (j for j in range(n) if perm[j] != j):
            a, b = K[i, j], K[i, perm[j]]
            if a != 0 and b != 0:
                sign[i] = 1.0 if a * b > 0 else -1.0
                break
    return np.array(perm), sign


def signed_permutation(perm, sign) -> np.ndarray:
    """The matrix ``R`` of ``(R x)_i = sign[i] x[perm[i]]``."""
    R = np.zeros((len(perm), len(perm)))
    R[np.arange(len(perm)), np.asarray(perm)] = sign
    return R


def state_mirror(perm, sign, reduction=None) -> np.ndarray | None:
    """The coordinates' mirror ``(perm, sign)`` on the states, as an orthogonal matrix: on
    ``[q; v]``, or on a reduced car's ``[z; w]`` (:class:`~damper_casadi.analysis.descriptor.
    Reduction`, ``q = Rq z``, ``v = Rv w + ...``) ``diag(Rq^T Rm Rq, Rv^T Rm Rv)`` where ``Rq``
    and ``Rv`` have orthonormal columns whose span the mirror ``Rm`` keeps; else None."""
    Rm = signed_permutation(perm, sign)
    if reduction is None:
        return np.kron(np.eye(2), Rm)
    blocks = []
    for B in (reduction.Rq, reduction.Rv):
        if not np.allclose(B.T @ B, np.eye(B.shape[1]), atol=1e-12):
            return None
        Rb = B.T @ Rm @ B
        if np.max(np.abs(Rm @ B - B @ Rb), initial=0.0) > 1e-12:
            return None                         # the mirror leaves the reduced states' span
        blocks.append(Rb)
    n1, n2 = blocks[0].shape[0], blocks[1].shape[0]
    R = np.zeros((n1 + n2, n1 + n2))
    R[:n1, :n1], R[n1:, n1:] = blocks
    return R


def is_mirror_invariant(R: np.ndarray, *mats) -> bool:
    """Whether every square matrix of ``mats`` equals its mirror image ``R X R^T`` to
    :data:`MIRROR_TOL` of its largest entry."""
    for X in mats:
        scale = float(np.max(np.abs(X))) if X.size else 0.0
        if scale > 0 and float(np.max(np.abs(R @ X @ R.T - X))) > MIRROR_TOL * scale:
            return False
    return True


def mirror_halves(R: np.ndarray) -> list[np.ndarray] | None:
    """``[Vs, Va]``: orthonormal bases of the states the mirror ``R`` (a symmetric orthogonal
    involution) keeps (``R v = v``) and of those it reverses (``R v = -v``); empty halves left
    out, and None where ``R`` is no such mirror."""
    if not (np.allclose(R, R.T, atol=1e-12) and np.allclose(R @ R, np.eye(R.shape[0]), atol=1e-12)):
        return None
    lam, V = np.linalg.eigh(R)
    return [V[:, m] for m in (lam > 0, lam < 0) if np.any(m)]


# --- the covariance by blocks ----------------------------------------------------------------


class BlockCovariance:
    """The covariance and adjoint of a car driven by a fixed road subsystem (see the module).

    ``Ar``, ``Gr``: the road's state matrix and noise input (in the coordinates the screen
    solves in); ``W`` the noise intensity; ``mirror``: the mirror's orthogonal matrix on the
    car's and the road's states together (:func:`state_mirror` and the road's own), or None; used where the
    whole augmented ``Aa``, ``GG = G G^T`` and ``CC = Ca^T Ca`` at the first point are their own
    mirror images (the measured rows may trade places: left and right tyres).
    """

    def __init__(self, Ar: np.ndarray, Gr: np.ndarray, W: float, nx: int, mirror=None, Aa=None, GG=None, CC=None):
        import scipy.linalg

        self.nx, self.W = nx, W
        nr = Ar.shape[0]
        S, V = scipy.linalg.schur(Ar, output="real")
        self.P22 = refined(-W * (Gr @ Gr.T), Ar, sylvester(S, V, S, V), True)
        self.mirror = None
        halves = [(np.eye(nx), np.eye(nr))]
        if mirror is not None and is_mirror_invariant(mirror, Aa, GG, CC):
            cars, roads = mirror_halves(mirror[:nx, :nx]), mirror_halves(mirror[nx:, nx:])
            if cars is not None and roads is not None and len(cars) == len(roads) == 2:
                self.mirror = mirror
                self._Rc = mirror[:nx, :nx]   # each evaluation checks its state matrix A alone (the
                # parameters that could break the symmetry, one side's, act through it)
                halves = list(zip(cars, roads))
        self._halves = self._layout(halves, Ar, Gr)
        self._whole = self._layout([(np.eye(nx), np.eye(nr))], Ar, Gr) if self.mirror is not None else self._halves

    def _layout(self, halves, Ar, Gr) -> dict:
        """What a split keeps from evaluation to evaluation: the car's basis ``Zc`` (the halves'
        bases side by side) and each half's slice of it; the road's basis in each half's Schur
        vectors ``Rf = [Vr_h V_h]``, those Schur forms, and the road's covariance and noise input
        in them."""
        import scipy.linalg

        nr = Ar.shape[0]
        Zc = np.hstack([Vc for Vc, _ in halves])
        Rf = np.zeros((nr, nr))
        slices, at_c, at_r = [], 0, 0
        for Vc, Vr in halves:
            S, V = scipy.linalg.schur(Vr.T @ Ar @ Vr, output="real")
            Rf[:, at_r:at_r + Vr.shape[1]] = Vr @ V
            slices.append((slice(at_c, at_c + Vc.shape[1]), slice(at_r, at_r + Vr.shape[1]), S))
            at_c, at_r = at_c + Vc.shape[1], at_r + Vr.shape[1]
        P22t, G2t = Rf.T @ self.P22 @ Rf, Rf.T @ Gr
        return {"Zc": Zc, "Rf": Rf, "parts": [(c, r, S, P22t[r, r], G2t[r]) for c, r, S in slices]}

    def solve(self, A, E, G1, C1, C2, gradient: bool = True):
        """``(J, weights)``: the measure ``tr(Ca P Ca^T)`` of ``Aa = [[A, E], [0, Ar]]``, ``G = [G1;
        Gr]``, ``Ca = [C1, C2]``, and with ``gradient`` the gradient's weights ``(W1, W2, Y1,
        Y2)``: ``[W1, W2] = 2 [Q11 P11 + Q12 P12^T, Q11 P12 + Q12 P22]`` (the car's rows of ``2 (P
        Q)^T``) and ``[Y1, Y2] = 2 Ca P``; ``(inf, None)`` where the car is not stable. Each half
        is solved in its own Schur vectors (``A_h = U T U^T``, the road's ``S``): four triangular
        Sylvester equations; the halves' products are block diagonal in the orthogonal bases
        ``Lf = Zc diag(U_h)`` and ``Rf`` and are taken back once. An evaluation whose ``A`` is not
        its own mirror image (a free parameter of one side) is solved whole."""
        from scipy.linalg import lapack

        lay = self._halves
        if self.mirror is not None and not is_mirror_invariant(self._Rc, A):
            lay = self._whole
        Zc, Rf, parts = lay["Zc"], lay["Rf"], lay["parts"]
        At = Zc.T @ A @ Zc
        nx, nr, W = self.nx, Rf.shape[0], self.W
        Ub = np.zeros((nx, nx))
        schurs, ev = [], []
        for c, *_ in parts:
            out = lapack.dgees(_no_sort, At[c, c], compute_v=1, sort_t=0)
            T, wr, wi, U, info = out[0], out[2], out[3], out[4], out[-1]
            if info != 0:
                return float("inf"), None
            Ub[c, c] = U
            schurs.append(T)
            ev.append(wr + 1j * wi)
        if not is_stable(np.concatenate(ev)):
            return float("inf"), None
        Lf = Zc @ Ub
        Et, G1t, C1t, C2t = Lf.T @ E @ Rf, Lf.T @ G1, C1 @ Lf, C2 @ Rf
        J = 0.0
        K1, K2 = np.zeros((nx, nx)), np.zeros((nx, nr))
        H1, H2 = np.zeros((C1.shape[0], nx)), np.zeros((C1.shape[0], nr))
        for (c, r, S, P22t, G2t), T in zip(parts, schurs):
            Eh, G1h, C1h, C2h = Et[c, r], G1t[c], C1t[:, c], C2t[:, r]
            Y12 = _trsyl(T, S, -W * (G1h @ G2t.T) - Eh @ P22t, False)
            Y11 = _trsyl(T, T, -W * (G1h @ G1h.T) - Eh @ Y12.T - Y12 @ Eh.T, False)
            Y11 = (Y11 + Y11.T) / 2
            H1[:, c] = C1h @ Y11 + C2h @ Y12.T
            H2[:, r] = C1h @ Y12 + C2h @ P22t
            J += float(np.sum(H1[:, c] * C1h) + np.sum(H2[:, r] * C2h))
            if gradient:
                Z11 = _trsyl(T, T, -(C1h.T @ C1h), True)
                Z11 = (Z11 + Z11.T) / 2
                Z12 = _trsyl(T, S, -(C1h.T @ C2h) - Z11 @ Eh, True)
                K1[c, c] = Z11 @ Y11 + Z12 @ Y12.T
                K2[c, r] = Z11 @ Y12 + Z12 @ P22t
        if not gradient:
            return J, None
        return J, (2 * (Lf @ K1 @ Lf.T), 2 * (Lf @ K2 @ Rf.T), 2 * (H1 @ Lf.T), 2 * (H2 @ Rf.T))


def _no_sort(*_):
    return None


def _trsyl(T1, T2, R, adjoint: bool):
    """``X`` with ``T1 X + X T2^T = R`` (``adjoint``: ``T1^T X + X T2 = R``), ``T1``, ``T2`` real
    Schur forms (LAPACK ``dtrsyl``)."""
    from scipy.linalg import lapack

    Y, scale, info = lapack.dtrsyl(T1, T2, R, trana="T" if adjoint else "N", tranb="N" if adjoint else "T")
    if info < 0:
        raise DamperCasadiError(f"Sylvester equation: LAPACK dtrsyl argument {-info} was illegal")
    return Y / scale if scale != 1.0 else Y


#: a linear car is taken as stable while no eigenvalue's real part exceeds this fraction of
#: the largest eigenvalue's modulus, below zero (a mode less damped than that is undamped to
#: the arithmetic, its variance unbounded)
STABILITY_MARGIN = 1e-9


def is_stable(ev: np.ndarray) -> bool:
    """Whether every eigenvalue lies left of :data:`STABILITY_MARGIN` times the largest modulus."""
    return bool(np.max(ev.real) < -STABILITY_MARGIN * max(1.0, float(np.max(np.abs(ev)))))
