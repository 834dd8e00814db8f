"""The linear car with massless or velocity-only coordinates, reduced exactly to a state space.

``M v' = -K q - C v + B u`` with ``q' = v`` is an ordinary state space only if ``M`` is
regular and every coordinate has a static position. Two kinds of coordinate break that, both
from ideal strut networks (:mod:`damper_casadi.symbolic.networks`):

- a **massless** direction of the velocities (a strut node of mass 0 that no inerter touches,
  or the common motion of two nodes an inerter joins): ``Nv^T M = 0``, so its rows are the
  algebraic equation ``0 = Nv^T (-K q - C v + B u)``, solved for the velocity ``s`` along
  ``Nv`` (its damping ``Nv^T C Nv`` must be regular: a massless direction no damper holds has
  an undefined velocity, refused by name);
- an **unheld** direction of the positions (a node no spring holds, ``c-b``): ``K Nq = 0``, no
  force and no measured output depends on it, so it is left out (it would be a pure
  integrator of the node's velocity, a zero eigenvalue that a Lyapunov equation cannot take).

With ``q = Rq z`` and ``v = Rv w + Nv s`` (``Rq``, ``Rv`` orthonormal complements that keep
every other coordinate as itself) the state ``[z; w]`` follows a regular state space whose
response is the descriptor system's (index 1, so exactly; a test compares the quarter car at
node mass 0 with the networks' admittance formulation). The transforms are structural (which
directions are massless or unheld does not depend on the elements' values), so they are found
once numerically and the reduced matrices are built as CasADi expressions of the parameters,
with exact derivatives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from damper_casadi.errors import AnalysisError

#: a singular value of M or K below this fraction of the largest is a massless or unheld direction
RANK_TOL = 1e-10


def _complement(N: np.ndarray, n: int) -> np.ndarray:
    """An orthonormal basis of the complement of ``N``'s columns that keeps each coordinate
    outside ``N``'s support as its own unit vector (so those states keep their names)."""
    if N.shape[1] == 0:
        return np.eye(n)
    support = np.flatnonzero(np.max(np.abs(N), axis=1) > 1e-12)
    keep = [i for i in range(n) if i not in set(support)]
    cols = [np.eye(n)[:, i] for i in keep]
    import scipy.linalg

    inner = scipy.linalg.null_space(N[support].T)          # within the support, orthogonal to N
    for j in range(inner.shape[1]):
        c = np.zeros(n)
        c[support] = inner[:, j]
        cols.append(c)
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def _null(X: np.ndarray) -> np.ndarray:
    import scipy.linalg

    scale = max(float(np.max(np.abs(X))), 1e-300)
    N = scipy.linalg.null_space(X / scale, rcond=RANK_TOL)
    # a clean basis: exact zeros where a direction does not reach
    N[np.abs(N) < 1e-13] = 0.0
    return N


@dataclass(frozen=True)
class Reduction:
    """The constant transforms of one model's structure: ``q = Rq z``, ``v = Rv w + Nv s``."""

    Rq: np.ndarray
    Nq: np.ndarray
    Rv: np.ndarray
    Nv: np.ndarray

    @property
    def trivial(self) -> bool:
        return self.Nq.shape[1] == 0 and self.Nv.shape[1] == 0

    @property
    def n_positions(self) -> int:
        return self.Rq.shape[1]

    @property
    def nx(self) -> int:
        return self.Rq.shape[1] + self.Rv.shape[1]

    def velocity_state(self, coordinate: int) -> int:
        """The reduced state index of a coordinate's velocity (a coordinate with mass)."""
        hits = np.flatnonzero(np.abs(self.Rv[coordinate]) > 1e-12)
        if len(hits) != 1 or abs(self.Rv[coordinate, hits[0]] - 1.0) > 1e-12:
            raise AnalysisError(f"coordinate {coordinate} has no velocity state of its own in the reduced model")
        return self.n_positions + int(hits[0])

    def matrices(self, M, C, K, B, Cq, Cv, Du):
        """``(A, B, C, D)`` of the reduced state ``[z; w]`` from the descriptor's matrices
        (CasADi or NumPy; ``Cq``, ``Cv``, ``Du`` the outputs' parts in q, v and u)."""
        import casadi as ca

        Rq, Rv, Nv = (ca.DM(X) for X in (self.Rq, self.Rv, self.Nv))
        nu = B.shape[1]
        if self.Nv.shape[1]:
            G = Nv.T @ C @ Nv
            Sz = -ca.solve(G, Nv.T @ K @ Rq)
            Sw = -ca.solve(G, Nv.T @ C @ Rv)
            Su = ca.solve(G, Nv.T @ B)
            Vz, Vw, Vu = Nv @ Sz, Rv + Nv @ Sw, Nv @ Su
        else:
            Vz, Vw, Vu = ca.DM.zeros(Rq.shape[0], Rq.shape[1]), Rv, ca.DM.zeros(Rq.shape[0], nu)
        Mr = Rv.T @ M @ Rv
        A = ca.vertcat(ca.horzcat(Rq.T @ Vz, Rq.T @ Vw),
                       ca.horzcat(ca.solve(Mr, Rv.T @ (-K @ Rq - C @ Vz)), ca.solve(Mr, -(Rv.T @ C @ Vw))))
        Bm = ca.vertcat(Rq.T @ Vu, ca.solve(Mr, Rv.T @ (B - C @ Vu)))
        Cm = ca.horzcat(Cq @ Rq + Cv @ Vz, Cv @ Vw)
        return A, Bm, Cm, Du + Cv @ Vu


def reduction(M: np.ndarray, K: np.ndarray, C: np.ndarray, measured_q: np.ndarray | None = None,
              names: tuple = ()) -> Reduction:
    """The structure's transforms from numeric ``M``, ``K``, ``C`` (at any regular values of the
    elements); ``measured_q``: the position parts of the outputs that must not see a dropped
    direction; ``names`` the coordinates' names for the errors."""
    n = M.shape[0]
    Nv = _null(M)
    Nq = _null(K)
    label = (lambda N: ", ".join(names[i] for i in np.flatnonzero(np.max(np.abs(N), axis=1) > 1e-12))) \
        if names else (lambda N: "some coordinates")
    if Nv.shape[1]:
        G = Nv.T @ C @ Nv
        if np.linalg.matrix_rank(G, tol=RANK_TOL * max(float(np.max(np.abs(C))), 1e-300)) < Nv.shape[1]:
            raise AnalysisError(f"a massless motion of {label(Nv)} is held by no damper: its velocity is "
                                "undefined (give the strut nodes a mass, or put a damper on the node)")
    if Nq.shape[1] and measured_q is not None and measured_q.size:
        seen = np.max(np.abs(measured_q @ Nq)) if measured_q.size else 0.0
        if seen > 1e-9 * max(float(np.max(np.abs(measured_q))), 1e-300):
            raise AnalysisError(f"the position of {label(Nq)} is held by no spring but measured: it has no "
                                "stationary value")
    return Reduction(Rq=_complement(Nq, n), Nq=Nq, Rv=_complement(Nv, n), Nv=Nv)
