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
                self.mirror = mirror   # each evaluation checks its state matrix A alone (the
                # parameters that could break the symmetry, one side's, act through it)
                halves = list(zip(cars, roads))
        self._halves = self._layout(halves, Ar, Gr)
        self._whole = self._layout([(np.eye(nx), np.eye(nr))], Ar, Gr) if self.mirror is not None else self._halves
        from damper_casadi.compiled.screen_kernel import kernel

        self._kernel = kernel()   # (None: the NumPy arithmetic of solve())
        self._road_f = None       # the road's Cr, Ar, Gr for the kernel (Fortran order), on first use

    def _layout(self, halves, Ar, Gr) -> dict:
        """What a split keeps from evaluation to evaluation: the car's basis ``Zc`` (the halves'
        bases side by side) and each half's slice of it, the road's basis ``Rf = [Vr_h V_h]`` in
        each half's Schur vectors with each half's slice and Schur form ``S_h``, and the road's
        covariance and noise input in that basis (each half's road covariance alone: the
        others' blocks are zero)."""
        import scipy.linalg

        nr = Ar.shape[0]
        Zc = np.hstack([Vc for Vc, _ in halves])
        Rf = np.zeros((nr, nr))
        parts, at_c, at_r = [], 0, 0
        for Vc, Vr in halves:
            S, V = scipy.linalg.schur(Vr.T @ Ar @ Vr, output="real")
            r = slice(at_r, at_r + Vr.shape[1])
            Rf[:, r] = Vr @ V
            parts.append((slice(at_c, at_c + Vc.shape[1]), r, S))
            at_c, at_r = at_c + Vc.shape[1], r.stop
        P22t = Rf.T @ self.P22 @ Rf
        for _, r, _ in parts:
            P22t[r, :r.start] = P22t[r, r.stop:] = 0.0
        return {"Zc": Zc, "Rf": Rf, "parts": parts, "P22t": P22t, "G2t": Rf.T @ Gr}

    def solve(self, A, E, G1, C1, C2, gradient: bool = True):
        """``(J, weights)``: the measure ``tr(Ca P Ca^T)`` of ``Aa = [[A, E], [0, Ar]]``, ``G = [G1;
        Gr]``, ``Ca = [C1, C2]``, and with ``gradient`` the gradient's weights ``(W1, W2, Y1,
        Y2)``: ``[W1, W2] = 2 [Q11 P11 + Q12 P12^T, Q11 P12 + Q12 P22]`` (the car's rows of ``2 (P
        Q)^T``) and ``[Y1, Y2] = 2 Ca P``; ``(inf, None)`` where the car is not stable. Each half
        is solved in its own Schur vectors (``A_h = U_h T_h U_h^T``, the road's ``S_h``): four
        triangular Sylvester equations a half. In the bases ``Lf = Zc diag(U_h)`` and ``Rf`` every
        matrix of the split system is block diagonal, so each product is formed whole (one call
        instead of one a half) and its diagonal blocks solved for; the weights are taken back
        once. An evaluation whose ``A`` is not its own mirror image (a free parameter of one
        side) is solved whole."""
        from scipy.linalg import lapack

        lay = self._halves
        At = lay["Zc"].T @ A @ lay["Zc"]
        if self.mirror is not None and not _block_diagonal(At, lay["parts"]):
            lay = self._whole
            At = A
        Zc, Rf, parts, P22t = lay["Zc"], lay["Rf"], lay["parts"], lay["P22t"]
        nx, nr, W = self.nx, Rf.shape[0], self.W
        Ub = np.zeros((nx, nx))
        schurs, ev = [], []
        for c, _, _ in parts:
            out = lapack.dgees(_no_sort, At[c, c], compute_v=1, sort_t=0)
            if out[-1] != 0:
                return float("inf"), None
            Ub[c, c] = out[4]
            schurs.append(out[0])
            ev.append(out[2] + 1j * out[3])
        if not is_stable(np.concatenate(ev)):
            return float("inf"), None
        Lf = Zc @ Ub
        Et, G1t, C1t, C2t = Lf.T @ E @ Rf, Lf.T @ G1, C1 @ Lf, C2 @ Rf
        Y12, Y11 = np.zeros((nx, nr)), np.zeros((nx, nx))
        R = -W * (G1t @ lay["G2t"].T) - Et @ P22t
        for (c, r, S), T in zip(parts, schurs):
            Y12[c, r] = _trsyl(T, S, R[c, r], False)
        EY = Et @ Y12.T
        R = -W * (G1t @ G1t.T) - EY - EY.T
        for (c, _, _), T in zip(parts, schurs):
            Y11[c, c] = _trsyl(T, T, R[c, c], False)
        Y11 = (Y11 + Y11.T) / 2
        H1 = C1t @ Y11 + C2t @ Y12.T
        H2 = C1t @ Y12 + C2t @ P22t
        J = float(np.sum(H1 * C1t) + np.sum(H2 * C2t))
        if not gradient:
            return J, None
        Z12, Z11 = np.zeros((nx, nr)), np.zeros((nx, nx))
        R = -(C1t.T @ C1t)
        for (c, _, _), T in zip(parts, schurs):
            Z11[c, c] = _trsyl(T, T, R[c, c], True)
        Z11 = (Z11 + Z11.T) / 2
        R = -(C1t.T @ C2t) - Z11 @ Et
        for (c, r, S), T in zip(parts, schurs):
            Z12[c, r] = _trsyl(T, S, R[c, r], True)
        K1 = Z11 @ Y11 + Z12 @ Y12.T
        K2 = Z11 @ Y12 + Z12 @ P22t
        return J, (2 * (Lf @ K1 @ Lf.T), 2 * (Lf @ K2 @ Rf.T), 2 * (H1 @ Lf.T), 2 * (H2 @ Rf.T))

    def evaluate(self, A, Br, X, Cm, Dm, Cr, Ar, Gr, m: float, gradient: bool = True):
        """``(J, Mx, Ym)`` of one screen evaluation by the compiled kernel (``dc_screen_evaluate``:
        the blocks ``E = Br Cr - A X + X Ar``, ``G1 = X Gr``, ``C1 = Cm / m``, ``C2 = Dm Cr / m - C1
        X`` formed there, :meth:`solve`'s arithmetic, and its weights taken back through the road
        offset ``X``: ``Mx = [W1 - W2 X^T, W2]``, ``Ym = [Y1 - Y2 X^T, Y2] / m``); ``(inf, None,
        None)`` where the car is not stable. Only where :attr:`_kernel` is set."""
        nx, nm = self.nx, Cm.shape[0]
        if self._road_f is None:
            self._road_f = tuple(np.asfortranarray(M, dtype=float) for M in (Cr, Ar, Gr))
        args = [np.asfortranarray(M, dtype=float) for M in (A, Br, X, Cm, Dm)] + list(self._road_f)
        for lay in (self._halves, self._whole):
            tables = lay.get("c")
            if tables is None or tables["nm"] != nm:
                tables = lay["c"] = _kernel_tables(self._kernel, lay, nx, nm, self.W,
                                                   lay is self._halves and self.mirror is not None)
            out = tables["out"]
            code = self._kernel.evaluate(tables["ints"].ctypes.data, tables["dbl"].ctypes.data,
                                         *(a.ctypes.data for a in args), Br.shape[1], float(m),
                                         1 if gradient else 0, out.ctypes.data, tables["work"].ctypes.data,
                                         tables["iwork"].ctypes.data)
            if code == 2:
                continue   # the halves are coupled at this point: solved whole
            if code == 1:
                return float("inf"), None, None
            if code != 0:
                raise DamperCasadiError(f"the screen kernel returned {code}")
            if not gradient:
                return float(out[0]), None, None
            cols = nx + tables["nr"]
            Mx = out[1:1 + nx * cols].reshape((nx, cols), order="F").copy()
            Ym = out[1 + nx * cols:].reshape((nm, cols), order="F").copy()
            return float(out[0]), Mx, Ym
        raise DamperCasadiError("the screen kernel: the whole system was reported coupled")


def _kernel_tables(k, lay: dict, nx: int, nm: int, W: float, check: bool) -> dict:
    """The compiled kernel's description of the layout ``lay`` for ``nm`` measured rows: the
    table of sizes and pointers (into the arrays kept beside it), the constants, the
    workspaces and the output buffer (see ``drivers/screen_kernel.c``)."""
    keep = [np.asfortranarray(lay[key], dtype=float) for key in ("Zc", "Rf", "P22t", "G2t")]
    Ss = [np.asfortranarray(S, dtype=float) for _, _, S in lay["parts"]]
    nr, ng = keep[1].shape[0], keep[3].shape[1]
    identity = len(lay["parts"]) == 1 and np.array_equal(keep[0], np.eye(nx))
    ints = [nx, nr, nm, ng, len(lay["parts"]), 1 if check else 0,
            0 if identity else keep[0].ctypes.data, keep[1].ctypes.data, keep[2].ctypes.data, keep[3].ctypes.data]
    for (c, r, _), S in zip(lay["parts"], Ss):
        ints += [c.start, c.stop - c.start, r.start, r.stop - r.start, S.ctypes.data]
    return {"nm": nm, "nr": nr, "keep": keep + Ss, "ints": np.array(ints, dtype=np.int64),
            "dbl": np.array([W, MIRROR_TOL, STABILITY_MARGIN]),
            "work": np.zeros(k.work_size(nx, nr, nm, ng)), "iwork": np.zeros(3 * nx + 2 * max(nx, nr) + 8, dtype=np.intc),
            "out": np.zeros(1 + (nx + nm) * (nx + nr))}


def _block_diagonal(At: np.ndarray, parts) -> bool:
    """Whether ``At`` (a state matrix in the halves' basis) couples no half to another beyond
    :data:`MIRROR_TOL` of its largest entry: the car is its own mirror image (each evaluation
    checks this, since a free parameter of one side would break it)."""
    if len(parts) < 2:
        return True
    c0, c1 = parts[0][0], parts[1][0]
    scale = float(np.max(np.abs(At)))
    return max(float(np.max(np.abs(At[c0, c1]))), float(np.max(np.abs(At[c1, c0])))) <= MIRROR_TOL * scale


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
