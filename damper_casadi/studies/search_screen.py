"""Topology search, the linear screen: each candidate's model, and its free values minimising a
random-road measure of the linearised car (Lyapunov equations, exact gradients); see
:mod:`damper_casadi.studies.topology_search`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.studies.screen_blocks import STABILITY_MARGIN, is_stable, sylvester
from damper_casadi.studies.screen_blocks import refined as _refined
from damper_casadi.studies.search_file import MEASURES, Candidate, SearchError, SearchSpec, _is_strut_spring, _sibling

# --- models of candidates ----------------------------------------------------------------


def base_values(spec: SearchSpec, options: dict) -> dict:
    """The parameter set's values [SI] for the base model with ``options`` (the conventional
    strut's parameters included), with the search's fixed values."""
    from damper_casadi.catalog import load_parameters, resolve_model

    src = resolve_model(spec.model)
    conv = {k: v for k, v in options.items() if k not in ("strut_front", "strut_rear", "heave_front", "heave_rear")}
    if "strut" in conv:
        conv["strut"] = "c"
    conv["anti_roll_bars"] = False if "anti_roll_bars" in src.options() else None
    conv = {k: v for k, v in conv.items() if v is not None}
    vals = dict(load_parameters(src, spec.params, **conv).values)
    vals.update(spec.fixed)
    return vals


def candidate_model(spec: SearchSpec, cand: Candidate, damper: str = "linear", extra_options: dict | None = None,
                    start: dict | None = None, values: dict | None = None):
    """The candidate as a :class:`Model`: the base model built with the candidate's options,
    the set's values, each new parameter at ``start`` (or the middle of its bounds)."""
    from damper_casadi.catalog import Model, resolve_model

    src = resolve_model(spec.model)
    opts = dict(spec.options)
    opts.update(extra_options or {})
    opts.update(dict(cand.options))
    if "damper" in src.options():
        opts["damper"] = damper
    if "inerters" in src.options():
        opts["inerters"] = False
    top = src.make_topology(**opts)
    base = dict(values) if values is not None else base_values(spec, {**opts, "damper": damper})
    used = [s.name for s in top.parameter_symbols]
    roles = top.parameter_roles()
    vals = {}
    for k in used:
        if start and k in start:
            vals[k] = float(start[k])
        elif k in ("karb_f", "karb_r") and k[-1] not in cand.arb:
            vals[k] = 0.0
        elif k == "m_node":
            vals[k] = spec.node_mass
        elif k in base:
            vals[k] = base[k]
        else:
            kind = roles.get(k, "stiffness" if _is_strut_spring(k) else None)
            lo, hi = spec.bounds.get(kind, (None, None))
            if lo is None:
                # a knee velocity of a second damper or a heave element: the axle damper's
                first = _sibling(k, base)
                if first:
                    vals[k] = base[first]
                    continue
                raise SearchError(f"candidate {cand.label!r}: no value for parameter {k!r} ({kind or 'unknown kind'})")
            vals[k] = math.sqrt(lo * hi) if lo > 0 else hi / 10
    name = f"{src.name}_candidate"
    specs = dict(src.parameters)
    return Model.from_topology(top, vals, name=name, specs={k: v for k, v in specs.items() if k in used}), opts


# --- the linear screen -----------------------------------------------------------------


#: up to this many states (car and road filter) a screen solves its Lyapunov equations by
#: diagonalising the state matrix, or where its eigenvectors are too ill-conditioned for that
#: (:data:`EIG_MAX_CONDITION`) as one Kronecker-product linear system (one LU for the covariance
#: and the adjoint); above it by Bartels-Stewart (scipy.linalg.solve_continuous_lyapunov)
KRONECKER_MAX_STATES = 12

#: the diagonalised Lyapunov solve is used while ``||V||_F ||V^-1||_F`` of the state matrix's
#: eigenvectors stays below this (its error grows with the square of it; refined against the
#: equation's residual, 2e-12 from a 40-digit solve at 9e3 on the stiffest quarter car)
EIG_MAX_CONDITION = 1e6


def lyapunov(A: np.ndarray, Q: np.ndarray, method: str = "auto"):
    """``P`` with ``A P + P A^T = Q``, and a function giving ``X`` with ``A^T X + X A = R``
    (the adjoint equation of the gradient) from the same factorisation.

    ``method``: ``"auto"`` solves a system of at most :data:`KRONECKER_MAX_STATES` states by
    diagonalising ``A = V L V^-1`` (``P = V (V^-1 Q V^-T / (l_i + l_j)) V^T``, refined twice
    against the equation's own residual) where the eigenvectors are well conditioned
    (:data:`EIG_MAX_CONDITION`), else as the linear system ``(I (x) A + A (x) I) vec P = vec Q``
    (one LU, used transposed for the adjoint, refined twice); larger ones by Bartels-Stewart
    (the full car's eigenvectors are too ill-conditioned for the diagonalised solve, 1e6-2e7,
    and its matrices large enough that NumPy's overhead, which the diagonalised solve saves on
    small ones, does not count). ``"eig"``, ``"kronecker"`` and ``"schur"`` choose one. On the quarter car
    with a 1e7 N/m series spring (poles from 6e-4 to 3.6e3 rad/s) the refined Kronecker and
    diagonalised solutions are about 1e-12 from a 40-digit one, Bartels-Stewart's 3.5e-9
    (``tests/test_topology_search.py``).
    """
    import scipy.linalg

    m = A.shape[0]
    if method == "eig" or (method == "auto" and m <= KRONECKER_MAX_STATES):
        lam, V = np.linalg.eig(A)
        try:
            Vi = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            Vi = None
        if Vi is not None and (method == "eig" or np.linalg.norm(V) * np.linalg.norm(Vi) <= EIG_MAX_CONDITION):
            return _eig_lyapunov(A, Q, lam, V, Vi)
        method = "auto"
    if method == "schur" or (method == "auto" and m > KRONECKER_MAX_STATES):
        return _schur_lyapunov(A, Q)
    eye = np.eye(m)
    lu = scipy.linalg.lu_factor(np.kron(eye, A) + np.kron(A, eye), check_finite=False)

    def kron_solve(trans: int):
        """One solve with the one LU (``trans``: the transposed system, the adjoint ``A^T X + X A``)."""
        return lambda res: scipy.linalg.lu_solve(lu, res.ravel(order="F"), trans=trans,
                                                 check_finite=False).reshape(m, m, order="F")

    return _refined(Q, A, kron_solve(0), True), lambda R: _refined(R, A.T, kron_solve(1), False)


def _schur_lyapunov(A, Q):
    """:func:`lyapunov` by Bartels-Stewart from one real Schur form ``A = U T U^T``: the
    covariance ``T Y + Y T^T = U^T Q U`` and the adjoint ``T^T Y + Y T = U^T R U`` are both
    quasi-triangular Sylvester equations of that one ``T`` (LAPACK ``dtrsyl``; SciPy's
    ``solve_continuous_lyapunov`` computes the Schur forms of ``A`` and ``A^T`` for each)."""
    import scipy.linalg

    T, U = scipy.linalg.schur(A, output="real")
    P = sylvester(T, U, T, U)(Q)
    return (P + P.T) / 2, sylvester(T, U, T, U, adjoint=True)


def _eig_lyapunov(A, Q, lam, V, Vi):
    """:func:`lyapunov` by the eigendecomposition ``A = V diag(lam) Vi``: ``A^T = Vi^T diag(lam)
    V^T`` serves the adjoint; each solve refined twice against its residual."""
    D = lam[:, None] + lam[None, :]

    def diagonal(L, Li):
        return lambda res: (L @ ((Li @ res @ Li.T) / D) @ L.T).real

    return _refined(Q, A, diagonal(V, Vi), True), (lambda R: _refined(R, A.T, diagonal(Vi.T, V.T), False))


class _Buffered:
    """A CasADi function of dense vectors evaluated through its buffer (``Function.buffer``): no
    conversion to and from ``DM`` per call (about 2 us against 30-110 us for the screen's
    small functions). Each call returns a fresh copy of the one output."""

    def __init__(self, fn):
        self.fn = fn
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = np.zeros(fn.nnz_out(0))
        self._buf, self._trigger = fn.buffer()
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._out))

    def __call__(self, *args) -> np.ndarray:
        for a, v in zip(self._args, args):
            a[:] = v
        self._trigger()
        return self._out.copy()


class Screen:
    """The linear random-road measure of one candidate model and its exact gradient.

    ``lyapunov``: a :func:`lyapunov` method (``"auto"``: diagonalised, else a Kronecker linear
    system up to :data:`KRONECKER_MAX_STATES` states, else Bartels-Stewart). ``car``: the
    linear car (:class:`~damper_casadi.studies.search_assembly.LinearCar`) where it was
    assembled; by default derived from ``model``'s equations of motion.
    """

    lyapunov: str = "auto"

    def __init__(self, model, measure: str, road_class: str, speed: float, free: list[str], filter_hz: float = 1e-4,
                 weighting: str | None = None, car=None):
        import casadi as ca

        from damper_casadi.analysis.random_road import (
            default_road_model,
            road_inputs_of,
            road_intensity,
            road_subsystem,
        )
        from damper_casadi.symbolic import Spring, Tyre

        self.model = model
        self.measure = measure
        self.free = list(free)
        if car is None:
            from damper_casadi.studies.search_assembly import derived_car

            car = derived_car(model)
        self.assembled = car.A is None   # (derived cars come with their state space)
        self.param_names = tuple(car.param_names)
        self.output_names = tuple(car.output_names)
        self.coordinates = tuple(car.coordinates)
        top = model.topology
        n = len(car.coordinates)
        self.n = n
        # the measure's rows: (source, index) with source "acc" (a coordinate's acceleration,
        # a row of A/B once the states are known) or "out" (an output row of C/D)
        names = list(car.output_names)
        if measure == "comfort":
            roles = [c.role for c in self.coordinates]
            if roles.count("heave") != 1:
                raise SearchError(f"measure 'comfort' needs one heave coordinate in model '{model.name}'")
            rows = [("acc", roles.index("heave"))]
        elif measure == "road_holding":
            rows = [("out", names.index(f"{e.name}.load")) for e in top.elements if isinstance(e, Tyre)]
        else:
            rows = [("out", names.index(f"{e.name}.deflection")) for e in top.elements
                    if isinstance(e, Spring) and not e.angular and (e.name == "spring" or e.name.startswith("spring_"))]
        if not rows:
            raise SearchError(f"measure {measure!r}: model '{model.name}' has nothing to measure")
        self.p0 = np.array(car.p0, dtype=float)
        idx = [self.param_names.index(n) for n in self.free]
        self.idx = idx
        out_idx = [i for src, i in rows if src == "out"]
        A, B, C, D, p, red = self._linear(car, out_idx)
        self.reduction = red
        self.rows = [(src, i if src == "out" else (red.velocity_state(i) if red else n + i)) for src, i in rows]
        nx = A.shape[0]
        pf = ca.vertcat(*[p[i] for i in idx]) if idx else ca.SX.zeros(0, 1)
        # an evaluation needs the measured outputs only (a large strut has many outputs: their
        # rows and derivatives cost a 2-2-2 screen a third of its time); matrices() has them all
        Ce = C[out_idx, :] if out_idx else ca.SX.zeros(0, nx)
        De = D[out_idx, :] if out_idx else ca.SX.zeros(0, B.shape[1])
        self._erows = [(src, out_idx.index(i) if src == "out" else i) for src, i in self.rows]
        blocks = ca.densify(ca.vertcat(ca.vec(A), ca.vec(B), ca.vec(Ce), ca.vec(De)))
        # one dense output of the parameters (the state and inputs are 0 at the point
        # linearised), evaluated through its buffer; the gradient as one vector-Jacobian product
        # of the blocks with the measure's weights on them (reverse mode: no Jacobian tensor of
        # every block in every parameter is formed, nor contracted in NumPy)
        w = ca.SX.sym("w", blocks.shape[0])
        self._f = _Buffered(ca.Function("screen", [p], [blocks]))
        self._vjp = _Buffered(ca.Function("screen_vjp", [p, w], [ca.jtimes(blocks, pf, w, True)]))
        self._full = ca.Function("screen_full", [p], [ca.densify(m) for m in (A, B, C, D)])
        self._mk = ca.Function("screen_mk", [p], [ca.densify(car.M), ca.densify(car.K)])
        self.nx, self.nu, self.ny = nx, B.shape[1], Ce.shape[0]
        road = road_inputs_of(SimpleNamespace(input_names=car.input_names), model)
        self.ridx = [list(car.input_names).index(r) for r in road]
        # the measured rows as index arrays (the gradient's scatter): "acc" rows of A and B,
        # "out" rows of the measured C and D
        self._acc = np.array([q for q, (src, _) in enumerate(self._erows) if src == "acc"], dtype=int)
        self._acc_rows = np.array([i for src, i in self._erows if src == "acc"], dtype=int)
        self._out = np.array([q for q, (src, _) in enumerate(self._erows) if src == "out"], dtype=int)
        self._out_rows = np.array([i for src, i in self._erows if src == "out"], dtype=int)
        self._acc_ix = np.ix_(self._acc_rows, self.ridx)   # (their road-input columns, formed once)
        self._out_ix = np.ix_(self._out_rows, self.ridx)
        rm = default_road_model(road)
        self.road_inputs, self.road_model, self._blocks = tuple(road), rm, None
        self.W = road_intensity(road_class, speed)
        Ar, Gr, Cr, _ = road_subsystem(road, filter_hz, rm, model, speed, road_class)
        self.Ar, self.Gr, self.Cr = Ar, Gr, Cr
        # the comfort measure's ISO 2631-1 weighting: its filter's states appended (one row)
        self.weighting = weighting
        if weighting is not None:
            from damper_casadi.analysis.iso2631 import weighting_state_space

            if len(self.rows) != 1:
                raise SearchError(f"a frequency weighting needs a measure of one signal; {measure!r} has "
                                  f"{len(self.rows)}")
            self.filter = weighting_state_space(weighting)

    def _linear(self, car, out_rows: list):
        """``(A, B, C, D, p, reduction)``: the linear car's state space as CasADi expressions of
        the parameters ``p``. A car whose mass matrix is regular and whose every coordinate a
        spring holds is taken as it is (``reduction`` None; an assembled car's ``M v' = ...``
        solved for the accelerations); one with massless or velocity-only strut nodes is
        reduced exactly (:mod:`damper_casadi.analysis.descriptor`), its state ``[z; w]``."""
        import casadi as ca

        from damper_casadi.analysis.descriptor import reduction

        p, M, K, C, Bu, Cq, Cv, Du = car.p, car.M, car.K, car.C, car.Bu, car.Cq, car.Cv, car.Du
        n = M.shape[0]
        num = ca.Function("mck", [p], [M, K, C, Cq])(self.p0)
        Mn, Kn, Cn, Cqn = (np.array(a, dtype=float) for a in num)
        if np.linalg.matrix_rank(Mn) == n and np.linalg.matrix_rank(Kn) == n:
            if car.A is not None:
                return car.A, car.B, car.Cy, car.Dy, p, None
            X = ca.solve(M, ca.horzcat(-K, -C, Bu))
            A = ca.vertcat(ca.horzcat(ca.SX.zeros(n, n), ca.SX.eye(n)), X[:, :2 * n])
            return A, ca.vertcat(ca.SX.zeros(n, Bu.shape[1]), X[:, 2 * n:]), ca.horzcat(Cq, Cv), Du, p, None
        coords = tuple(c.name for c in car.coordinates)
        try:
            red = reduction(Mn, Kn, Cn, Cqn[out_rows] if out_rows else None, coords)
        except DamperCasadiError as e:
            raise SearchError(f"model '{self.model.name}': {e}") from None
        A, B, Cm, D = red.matrices(M, C, K, Bu, Cq, Cv, Du)
        return A, B, Cm, D, p, red

    def mass_stiffness(self, values: dict) -> tuple[np.ndarray, np.ndarray]:
        """``(M, K)`` of the linear car with the free parameters at ``values`` (the modes')."""
        M, K = self._mk(self._pvec(values))
        return np.array(M, dtype=float), np.array(K, dtype=float)

    def _mats(self, pvec):
        nx, nu, ny = self.nx, self.nu, self.ny
        flat = self._f(pvec)
        out, at = [], 0
        for shape in ((nx, nx), (nx, nu), (ny, nx), (ny, nu)):
            size = shape[0] * shape[1]
            out.append(flat[at:at + size].reshape(shape, order="F"))
            at += size
        return tuple(out)

    def _gradient(self, pvec, Mx: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """``dJ/dfree`` from the weights of ``dJ = sum(Mx * [dA, dB_r Cr]) + sum(Y * dCa_rows)``
        (``Mx``: the car's rows of the augmented state matrix, ``Y``: the measured rows over the
        car's and the road's states), mapped onto the blocks ``A, B, C, D`` and pulled back
        through the parameters in one reverse sweep."""
        nx, nu, ny, ridx, Cr = self.nx, self.nu, self.ny, self.ridx, self.Cr
        wA, wB = Mx[:, :nx].copy(), np.zeros((nx, nu))
        wB[:, ridx] = Mx[:, nx:] @ Cr.T
        wC, wD = np.zeros((ny, nx)), np.zeros((ny, nu))
        Yr = Y[:, nx:] @ Cr.T
        # (each measured row is a distinct row of A or C: no index repeats)
        if self._acc.size:
            wA[self._acc_rows] += Y[self._acc, :nx]
            wB[self._acc_ix] += Yr[self._acc]
        if self._out.size:
            wC[self._out_rows] = Y[self._out, :nx]
            wD[self._out_ix] = Yr[self._out]
        w = np.concatenate([wA.ravel(order="F"), wB.ravel(order="F"), wC.ravel(order="F"), wD.ravel(order="F")])
        return self._vjp(pvec, w)

    def set_values(self, values: dict) -> None:
        """Replace fixed parameters' values (SI) of the model's set, e.g. the static spring of
        a screen at several stiffnesses: the candidate's functions are built once."""
        for k, v in values.items():
            self.p0[self.param_names.index(k)] = float(v)

    def _pvec(self, values) -> np.ndarray:
        """The parameter vector: the model's values with the free ones from ``values`` (a dict
        by name, or an array in :attr:`free`'s order)."""
        pvec = self.p0.copy()
        if isinstance(values, np.ndarray):
            pvec[self.idx] = values
            return pvec
        for n, i in zip(self.free, self.idx):
            pvec[i] = values[n]
        return pvec

    def at(self, values: dict):
        """``(A, B, C, D)`` with the free parameters at ``values``, ``C`` and ``D`` the measured
        outputs' rows only (the rows :attr:`_erows` index)."""
        return self._mats(self._pvec(values))[:4]

    def with_filter(self, Aa, G, Ca):
        """``(A, G, c)``: the augmented system with the weighting filter
        ``x_w' = A_w x_w + B_w (Ca x)`` appended, its output ``c`` the weighted signal."""
        Aw, Bw, Cw, _ = self.filter
        n, m = Aa.shape[0], Aw.shape[0]
        big = np.zeros((n + m, n + m))
        big[:n, :n], big[n:, :n], big[n:, n:] = Aa, Bw @ Ca, Aw
        return big, np.vstack([G, np.zeros((m, G.shape[1]))]), np.concatenate([np.zeros(n), Cw.ravel()]).reshape(1, -1)

    def _measured(self, A, B, C, D):
        """``(Cm, Dm)``: :meth:`_rows` of the measured rows :attr:`_erows` (``C``, ``D`` those
        outputs' rows), by the index arrays the gradient's scatter uses."""
        Cm = np.empty((len(self._erows), self.nx))
        Dm = np.empty((len(self._erows), len(self.ridx)))
        Cm[self._acc], Dm[self._acc] = A[self._acc_rows], B[self._acc_ix]
        Cm[self._out], Dm[self._out] = C[self._out_rows], D[self._out_ix]
        return Cm, Dm

    def _rows(self, A, B, C, D, rows):
        Cm = np.array([A[i] if src == "acc" else C[i] for src, i in rows])
        Dm = np.array([B[i] if src == "acc" else D[i] for src, i in rows])
        return Cm, Dm[:, self.ridx]

    def evaluate(self, values: dict, gradient: bool = True):
        """``(J, dJ/dfree)``: the measure's mean square [unit^2] and its gradient."""

        pvec = self._pvec(values)
        A, B, C, D = self._mats(pvec)
        if not np.all(np.isfinite(A)):
            return math.inf, None
        if self.weighting is None and self.lyapunov == "auto" and self.nx > KRONECKER_MAX_STATES:
            return self._evaluate_blocks(pvec, A, B, C, D, gradient)
        ev = np.linalg.eigvals(A)
        if not is_stable(ev):
            return math.inf, None
        Aa, G, Ca, T, Ti = self.augmented(A, B, C, D, self._erows)
        n = Aa.shape[0]
        if self.weighting is not None:
            Aa, G, Ca = self.with_filter(Aa, G, Ca)
        P, solve_adjoint = lyapunov(Aa, -self.W * (G @ G.T), self.lyapunov)
        J = float(np.trace(Ca @ P @ Ca.T))
        if not gradient:
            return J, None
        Q = solve_adjoint(-(Ca.T @ Ca))
        # dJ = 2 tr(Q dAa P) + 2 tr(Ca P dCa^T) (the second only without a weighting filter, whose
        # output row is constant; with it, the measured rows enter through the filter's input
        # block Bw dCa of the big matrix). With dAa = T X Ti (X: the car's rows of [dA, dB_r Cr])
        # and dCa = [dC, dD_r Cr] Ti, the weights on X and on the measured rows are
        W2 = 2 * (P @ Q).T
        if self.weighting is None:
            Ymeas = 2 * (Ca @ P) @ Ti.T
        else:
            Ymeas = (self.filter[1].T @ W2[n:, :n]) @ Ti.T
            W2 = W2[:n, :n]
        Mx = (T.T @ W2 @ Ti.T)[:self.nx]
        return J, self._gradient(pvec, Mx, Ymeas / math.sqrt(len(self.rows)))

    def _evaluate_blocks(self, pvec, A, B, C, D, gradient: bool):
        """:meth:`evaluate` of a large car by its structure (:mod:`~damper_casadi.studies.
        screen_blocks`): the road block's covariance once, each mirror half's covariance and
        adjoint from one Schur form of its own states. The similarity ``T = [[I, X], [0, I]]`` of
        :meth:`augmented` is applied by blocks: ``E = Br Cr - A X + X Ar``, ``G1 = X Gr``, ``C2 =
        Cm_road - C1 X`` (the augmented matrices are formed only once, for the mirror's check)."""
        Br = B[:, self.ridx]
        m = math.sqrt(len(self.rows))
        Cm, Dm = self._measured(A, B, C, D)
        X = self._road_offset(A, Br)
        if self._blocks is None:
            self._blocks = self._block_covariance(pvec, A, B, C, D)
        if self._blocks._kernel is not None:   # the same arithmetic in C
            J, Mx, Ym = self._blocks.evaluate(A, Br, X, Cm, Dm, self.Cr, self.Ar, self.Gr, m, gradient)
            return J, (None if Mx is None else self._gradient(pvec, Mx, Ym))
        C1 = Cm / m
        E = Br @ self.Cr - A @ X + X @ self.Ar
        G1 = X @ self.Gr
        C2 = (Dm @ self.Cr) / m - C1 @ X
        J, weights = self._blocks.solve(A, E, G1, C1, C2, gradient)
        if weights is None:
            return J, None
        # the weights 2 (P Q)^T on the augmented matrix's car rows and 2 Ca P on the measured
        # rows (as evaluate() forms them from the whole P and Q; Q22 is not needed: no parameter
        # enters the road's rows), each times Ti^T = [[I, 0], [-X^T, I]]
        W1, W2, Y1, Y2 = weights
        Mx = np.hstack([W1 - W2 @ X.T, W2])
        Ymeas = np.hstack([Y1 - Y2 @ X.T, Y2])
        return J, self._gradient(pvec, Mx, Ymeas / m)

    def _block_covariance(self, pvec, A, B, C, D):
        """The :class:`~damper_casadi.studies.screen_blocks.BlockCovariance` of this car and
        road, with the left-right mirror where the coordinates, the reduction and the road have
        one and the augmented system at this first point is its own mirror image."""
        import scipy.linalg

        from damper_casadi.analysis.random_road import road_mirror
        from damper_casadi.studies.screen_blocks import (
            BlockCovariance,
            coordinate_mirror,
            signed_permutation,
            state_mirror,
        )

        nx = self.nx
        Aa, G, Ca, _, _ = self.augmented(A, B, C, D, self._erows)
        mirror = None
        coords = coordinate_mirror([c.name for c in self.coordinates], self._mk(pvec)[1].full())
        car = None if coords is None else state_mirror(*coords, self.reduction)
        road = road_mirror(self.road_inputs, self.road_model, self.Ar.shape[0])
        if car is not None and road is not None:
            mirror = scipy.linalg.block_diag(car, signed_permutation(*road))
        return BlockCovariance(self.Ar, self.Gr, self.W, nx, mirror, Aa, G @ G.T, Ca.T @ Ca)

    def matrices(self, values: dict | None = None):
        """``(A, B, C, D)`` of the linearised car at the model's values with ``values`` over them."""
        pvec = self.p0.copy()
        for k, v in (values or {}).items():
            pvec[self.param_names.index(k)] = float(v)
        return tuple(np.array(m, dtype=float) for m in self._full(pvec))

    def augmented(self, A, B, C, D, rows=None):
        """``(Aa, G, Ca, T, Ti)``: the car with the road's shaping filter (white noise of
        intensity ``W`` through ``G``), the measure's rows ``Ca`` (over ``sqrt`` of their count),
        in the coordinates of the similarity ``T`` (``Ti`` its inverse). ``C``, ``D``: every
        output's rows (:meth:`matrices`), or with ``rows`` the measured ones only."""
        nx, nr = self.nx, self.Ar.shape[0]
        Br = B[:, self.ridx]
        Aa = np.zeros((nx + nr, nx + nr))
        Aa[:nx, :nx] = A
        Aa[:nx, nx:] = Br @ self.Cr
        Aa[nx:, nx:] = self.Ar
        G = np.vstack([np.zeros((nx, self.Gr.shape[1])), self.Gr])
        Cm, Dm = self._rows(A, B, C, D, self.rows if rows is None else rows)
        Ca = np.hstack([Cm, Dm @ self.Cr]) / math.sqrt(len(self.rows))
        X = self._road_offset(A, Br)
        T = np.eye(nx + nr)
        T[:nx, nx:] = X
        Ti = np.eye(nx + nr)
        Ti[:nx, nx:] = -X
        return T @ Aa @ Ti, T @ G, Ca @ Ti, T, Ti

    def _road_offset(self, A, Br) -> np.ndarray:
        """``X`` (car states x road states) of the similarity ``T = [[I, X], [0, I]]`` that
        measures positions from where the road would hold them statically (``q - S h``, ``X``'s
        position rows ``-S Cr``): the same variance, but the measure no longer takes the
        difference of the wandering road heights' huge variances (the high-pass filter's pole is
        slow), which cost the Lyapunov solution most of its digits. J does not depend on the
        transform, so holding it fixed at this point keeps the gradient exact."""
        from scipy.linalg import lapack

        n = self.n if self.reduction is None else self.reduction.n_positions
        # (LAPACK's dgesv directly: numpy.linalg.solve's checks cost as much as the solve here)
        out = lapack.dgesv(A[n:, :n], Br[n:]) if self.reduction is None else lapack.dgesv(A, Br)
        if out[-1] != 0:
            raise np.linalg.LinAlgError("the static offset of the road: a singular stiffness")
        X = np.zeros((self.nx, self.Ar.shape[0]))
        X[:n] = out[2][:n] @ self.Cr
        return X


#: the statuses of a screen that converged: stationary inside the box (or on its bounds), or
#: pressed against the stability margin (:func:`stability_limit`)
CONVERGED = ("optimal", "stability limit")


def stability_limit(screen: Screen, values: dict) -> str | None:
    """Where ``screen`` at ``values`` has a mode within twice :data:`STABILITY_MARGIN` of
    undamped, what it is (``"a 0.165 Hz mode of damping ratio 7e-08"``): the measure is not
    defined beyond, so a descent pressed against it ends there; else None."""
    A = screen.at(values)[0]
    ev = np.linalg.eigvals(A)
    worst = ev[int(np.argmax(ev.real))]
    if worst.real < -2 * STABILITY_MARGIN * max(1.0, float(np.max(np.abs(ev)))):
        return None
    return f"a {abs(worst) / (2 * math.pi):.3g} Hz mode of damping ratio {-worst.real / abs(worst):.1g}"


#: a parameter whose box starts at 0 (an inerter, an anti-roll bar) is evaluated no lower than
#: this fraction of its upper bound: its element's branch may degenerate as it vanishes (an ideal
#: ``b-k1`` branch resonates ever faster and less damped as ``b -> 0``, and at 0 its node is
#: undefined), so the optimum is then the smaller network's limit, approached from one start
#: near 0 (:func:`screen_candidate`)
ZERO_FLOOR = 1e-6


def _transform(lo: float, hi: float):
    """(to, back, dback, box) of a bounded parameter: logarithmic above a positive lower bound,
    linear (scaled by the upper bound) from zero, so that 0 itself can be the optimum (evaluated
    at :data:`ZERO_FLOOR` of the upper bound, the derivative below it the one above: a flat
    stretch would stop the search at 0 where the measure still falls away from it)."""
    if lo > 0:
        return (lambda v: math.log(v)), (lambda t: math.exp(t)), (lambda t: math.exp(t)), (math.log(lo), math.log(hi))
    return (lambda v: v / hi), (lambda t: max(t, ZERO_FLOOR) * hi), (lambda t: hi), (0.0, 1.0)


def _newton_polish(f, z, box, elasticities, J0: float, iterations: int = 40):
    """``(z, J)``: projected Newton steps from ``z`` on ``f(z) -> (J, g)`` in the box, the Hessian
    by forward differences of the exact gradient over the parameters no bound holds, damped
    (Levenberg) where it is not positive definite or a step does not descend; stops where no
    elasticity exceeds 1e-7 of J (what the descents ask)."""
    lo, hi = np.array([b[0] for b in box]), np.array([b[1] for b in box])
    z = np.array(z, dtype=float)
    J, g = f(z)
    J, g = float(J), np.array(g, dtype=float)
    for _ in range(iterations):
        el = elasticities(z, g)
        if not (J < 1e299 and max(abs(x) for x in el) > 1e-7 * J):
            break
        free = [i for i, x in enumerate(el) if x != 0.0]
        h = 1e-6 * (hi - lo)
        H = np.zeros((len(free), len(free)))
        for col, i in enumerate(free):
            zh = z.copy()
            step = h[i] if z[i] + h[i] <= hi[i] else -h[i]
            zh[i] += step
            H[:, col] = (np.array(f(zh)[1])[free] - g[free]) / step
        H = (H + H.T) / 2
        gf = g[free]
        lam = 0.0
        scale = max(1e-300, float(np.max(np.abs(np.diag(H)))))
        moved = False
        for _ in range(12):
            try:
                d = np.linalg.solve(H + lam * np.eye(len(free)), -gf)
            except np.linalg.LinAlgError:
                d = None
            if d is not None and float(gf @ d) < 0:
                zt = z.copy()
                zt[free] = np.clip(z[free] + d, lo[free], hi[free])
                Jt, gt = f(zt)
                if Jt < J:
                    z, J, g, moved = zt, float(Jt), np.array(gt, dtype=float), True
                    break
            lam = max(10 * lam, 1e-6 * scale)
        if not moved:
            break
    return z, J


def _polish(f, best, box, projected):
    """``(best, elasticities)``: a descent's best result taken to stationary where its line search
    stopped short: L-BFGS-B restarts, a truncated-Newton polish, then Newton steps."""
    import scipy.optimize

    # optimality: no parameter's elasticity above 1e-4 of J (a 1 % change of any one changes J
    # by less than 1e-6 of itself, to first order; the gradient's own noise is about 1e-5 on the
    # full car). L-BFGS-B's line search may stop 'ABNORMAL' short of it in a narrow valley; a
    # fresh start from its last point (its curvature memory dropped) then goes on
    pg = projected(best.x)
    for _ in range(5):
        if not (best.fun > 0 and max(abs(x) for x in pg) > 1e-7 * best.fun):
            break
        r = scipy.optimize.minimize(f, best.x, jac=True, method="L-BFGS-B", bounds=box,
                                    options={"maxiter": 500, "ftol": 1e-15, "gtol": 1e-12})
        if r.fun >= best.fun:   # no progress: a further restart from the same point would not make any
            break
        best = r
        pg = projected(best.x)
    if best.fun > 0 and max(abs(x) for x in pg) > 1e-4 * best.fun:
        # still short of stationary: a truncated-Newton polish (its own line search)
        r = scipy.optimize.minimize(f, best.x, jac=True, method="TNC", bounds=box,
                                    options={"maxfun": 2000, "ftol": 0.0, "xtol": 0.0, "gtol": 1e-12})
        if r.fun <= best.fun:
            best = r
            pg = projected(best.x)
    if best.fun > 0 and max(abs(x) for x in pg) > 1e-4 * best.fun:
        # a narrow flat valley both line searches give up in (an inerter-spring branch near its
        # bounds, a few 1e-6 of J left to gain): Newton steps on the exact gradient
        z, J_newton = _newton_polish(f, best.x, box, lambda z, g: projected(z, g), best.fun)
        if J_newton <= best.fun:
            best = scipy.optimize.OptimizeResult(x=z, fun=J_newton, success=False, message="Newton polish")
            pg = projected(best.x)
    return best, pg


#: a multi-start's descent that comes within this fraction of the box (in every transformed
#: parameter) of where an earlier descent ended, with its measure within :data:`SAME_END_J` of
#: that one's, is ended there: it has found the same local optimum, which the earlier descent
#: already took to stationary (the last part of a descent, its measure within 1e-6 of its end,
#: is about a third of its evaluations on the full car's 2-2-2 struts)
SAME_END_X = 1e-2
SAME_END_J = 1e-6


#: a descent's line search that tries a point nearer its last iterate than this fraction of
#: the box (in every transformed parameter), where the measure's change departs from what the
#: iterate's gradient predicts by more than :data:`NOISE_FLOOR` of the measure, ends it: it is
#: in the measure's own rounding (about 1e-9 of it on the full car's struts, where the road's
#: delay states make the covariance sensitive to the last bits of A), so the search would only
#: shrink its step further, fail, and restart L-BFGS-B to fail again (a sixth of the full car's
#: 2-2-2 screen's evaluations). A smooth measure (the quarter car's, to about 1e-15) is left to
#: L-BFGS-B's own restart, which there finds further descent
NOISE_STEP = 1e-9
NOISE_FLOOR = 1e-12


class _NoiseFloor(Exception):
    """A descent's line search has come below the measure's rounding (:data:`NOISE_STEP`)."""


def _same_end(z: np.ndarray, J: float, found: list, span: np.ndarray) -> bool:
    """Whether the point ``z`` with measure ``J`` is an earlier descent's end of ``found``
    (``(z, J)`` pairs) to :data:`SAME_END_X` and :data:`SAME_END_J`."""
    return any(abs(J - Jk) <= SAME_END_J * Jk and float(np.max(np.abs(z - zk) / span)) <= SAME_END_X
               for zk, Jk in found)


class _Measure:
    """The screen's measure of one candidate in the descents' coordinates ``z`` (each
    parameter's :func:`_transform`): ``f(z) -> (J, dJ/dz)``, the elasticities, and what the
    multi-start's descents keep (the running one's last iterate, the finished ones' ends)."""

    def __init__(self, screen: Screen, bounds: dict):
        self.screen, self.bounds = screen, bounds
        self.names = list(bounds)
        self.tr = [_transform(*bounds[n]) for n in self.names]
        self.box = [t[3] for t in self.tr]
        self.lo = np.array([bounds[n][0] for n in self.names])
        self.hi = np.array([bounds[n][1] for n in self.names])
        self.logs = self.lo > 0
        self.ordered = list(screen.free) == self.names
        self.span = np.array([max(b - a, 1e-300) for a, b in self.box])
        self.calls = 0
        self.last: dict = {}
        self.iterate: dict = {}   # the running descent's last iterate, ``{"z", "J", "g"}``
        self.found: list[tuple[np.ndarray, float]] = []   # the finished descents' ends
        self.again = False

    def values(self, z) -> dict:
        return {n: min(max(t[1](zi), self.bounds[n][0]), self.bounds[n][1]) for n, t, zi in zip(self.names, self.tr, z)}

    def f(self, z):
        self.calls += 1
        z = np.array(z, dtype=float)
        # values() and the chain rule's factor dv/dz, as arrays: exp(z) for the logarithmic
        # parameters, the upper bound for the linear ones
        dv = np.where(self.logs, np.exp(np.where(self.logs, z, 0.0)), self.hi)
        v = np.minimum(np.maximum(np.where(self.logs, dv, np.maximum(z, ZERO_FLOOR) * self.hi), self.lo), self.hi)
        J, g = self.screen.evaluate(v if self.ordered else dict(zip(self.names, v)))
        if not math.isfinite(J):
            J, g = 1e300, np.zeros(len(z))
        else:
            g = g * dv
        it = self.iterate
        if "g" in it and J < 1e299:
            dz = z - it["z"]
            if 0 < float(np.max(np.abs(dz) / self.span)) < NOISE_STEP and \
                    abs(J - it["J"] - float(it["g"] @ dz)) > NOISE_FLOOR * J:
                raise _NoiseFloor
        self.last.update(z=z, J=J, g=g)
        return J, g

    def projected(self, z, g=None):
        """Each parameter's elasticity ``v dJ/dv`` (zero where a bound holds it), in units of J."""
        if g is None:
            _, g = self.f(z)
        v = self.values(z)
        dv = [gi / t[2](zi) if t[2](zi) else 0.0 for gi, t, zi in zip(g, self.tr, z)]  # dJ/dv
        return [0.0 if (zi <= a + 1e-7 * (b - a) and gi > 0) or (zi >= b - 1e-7 * (b - a) and gi < 0)
                else dvi * v[n] for gi, dvi, zi, (a, b), n in zip(g, dv, z, self.box, self.names)]

    def _stop_when_stationary(self, intermediate_result):
        """Stop a descent once no elasticity exceeds 1e-7 of J (what the polish asks; the
        descent's own 1e-15 tolerance took a 2-2-2 strut's starts twice as many steps), or once
        it has come to an earlier descent's end (:func:`_same_end`)."""
        z, last = intermediate_result.x, self.last
        self.iterate.clear()
        if "z" in last and np.array_equal(last["z"], z) and 0 < last["J"] < 1e299:
            self.iterate.update(z=last["z"], J=last["J"], g=last["g"])
            if max(abs(x) for x in self.projected(z, last["g"])) <= 1e-7 * last["J"]:
                raise StopIteration
            if _same_end(z, last["J"], self.found, self.span):
                self.again = True
                raise StopIteration

    def descend(self, z0):
        """One descent (L-BFGS-B) from ``z0``: its result, or None where it came to an earlier
        descent's end (which went on to stationary from there)."""
        import scipy.optimize

        self.again = False
        self.iterate.clear()
        try:
            r = scipy.optimize.minimize(self.f, z0, jac=True, method="L-BFGS-B", bounds=self.box,
                                        callback=self._stop_when_stationary,
                                        options={"maxiter": 500, "ftol": 1e-15, "gtol": 1e-12})
        except _NoiseFloor:
            r = scipy.optimize.OptimizeResult(x=self.iterate["z"], fun=self.iterate["J"], success=False,
                                              message="line search below the measure's rounding")
        self.iterate.clear()
        if self.again:
            return None
        self.found.append((np.array(r.x, dtype=float), float(r.fun)))
        return r


def _starts(m: _Measure, starts: int, seed: int) -> list[np.ndarray]:
    """The descents' starts: the middle of the box, for each parameter whose box starts at 0
    the middle with it near 0 (the limit where the element vanishes, see :data:`ZERO_FLOOR`),
    and ``starts`` Sobol points."""
    import scipy.stats

    box = m.box
    mids = [np.array([(a + b) / 2 for a, b in box])]
    for i, (lo, _) in enumerate(m.bounds[n] for n in m.names):
        if lo == 0 and starts:
            z = mids[0].copy()
            z[i] = 1e-3
            mids.append(z)
    if starts:
        sob = scipy.stats.qmc.Sobol(len(box), seed=seed).random(max(1, 2 ** math.ceil(math.log2(starts))))[:starts]
        mids += [np.array([a + s * (b - a) for (a, b), s in zip(box, row)]) for row in sob]
    return mids


def screen_candidate(screen: Screen, bounds: dict, starts: int = 4, seed: int = 0) -> dict:
    """Minimise the screen's measure over ``bounds`` (name -> (lo, hi)) from the middle of
    the bounds and ``starts`` Sobol points; the best local optimum with its RMS."""
    if not bounds:
        J, _ = screen.evaluate({}, gradient=False)
        return {"params": {}, "mean_square": J, "value": math.sqrt(J) if math.isfinite(J) else math.inf,
                "status": "fixed" if math.isfinite(J) else "unstable", "starts": 0, "at_bound": {}}
    m = _Measure(screen, bounds)
    mids = _starts(m, starts, seed)
    best = None
    for z0 in mids:
        r = m.descend(z0)
        if r is not None and (best is None or r.fun < best.fun):
            best = r
    best, pg = _polish(m.f, best, m.box, m.projected)
    v = m.values(best.x)
    J = float(best.fun)
    stationary = J > 0 and max(abs(x) for x in pg) <= 1e-4 * J
    at = {}
    for n, (a, b), zi in zip(m.names, m.box, best.x):
        span = b - a
        if abs(zi - a) < 1e-5 * span:
            at[n] = "lower"
        elif abs(zi - b) < 1e-5 * span:
            at[n] = "upper"
    ok = J < 1e299
    status = "optimal" if ok and (best.success or stationary) else \
        ("unstable" if not ok else f"not stationary: {best.message}")
    limit = stability_limit(screen, v) if status.startswith("not stationary") else None
    out = {"params": {k: float(x) for k, x in v.items()}, "mean_square": J, "value": math.sqrt(J) if ok else math.inf,
           "status": "stability limit" if limit else status,
           "projected_gradient": float(max(abs(x) for x in pg) / J) if ok else float("nan"),
           "starts": len(mids), "at_bound": at, "evaluations": m.calls}
    if limit:
        # the descent pressed against the stability margin (its measure still falling towards
        # an undamped mode the road hardly excites): the optimum on the measure's domain, said so
        out["stability_limit"] = limit
    return out


def screen_values(spec: SearchSpec) -> tuple[dict | None, dict]:
    """``(linear options, values)``: the model options that make the screen's car linear, and
    the set's values for it (read once: the candidates' own parameters are free)."""
    linear = _linear_options(spec)
    conv = next(c for c in spec.candidates() if c.conventional)
    opts = {**spec.options, **dict(conv.options), **(linear or {})}
    if "damper" in _model_options(spec):
        opts["damper"] = "linear"
    return linear, base_values(spec, opts)


def screen_workers(backend: str, workers: int | None) -> int | None:
    """The screen's ``workers`` for a batch ``backend``: ``serial`` screens in this process (1),
    any other in worker processes (``workers``, all cores by default)."""
    return 1 if backend == "serial" else workers


def run_screen(spec: SearchSpec, progress=None, explain: int = 3, workers: int | None = None,
               on_conventional=None) -> list[dict]:
    """Screen every candidate; rows ranked by the measure (best first), each with the
    undamped modes of its optimum, the best ``explain`` with the frequency bands where they
    beat the conventional strut (:func:`winning_bands`); ``workers`` and ``on_conventional``
    as :func:`run_screen_at`'s (1: in this process)."""
    rows = run_screen_at(spec, [{}], progress, workers, on_conventional)[0]
    conv = next(r for r in rows if r["conventional"])
    if not math.isfinite(conv["value"]):
        return rows
    linear, values = screen_values(spec)
    cands = {c.label: c for c in spec.candidates()}
    ref = _spectrum(spec, cands[conv["network"]], conv["params"], linear, values)
    for r in [r for r in rows if not r["conventional"] and math.isfinite(r["value"])][:explain]:
        try:
            r["bands"] = winning_bands(ref, _spectrum(spec, cands[r["network"]], r["params"], linear, values))
        except DamperCasadiError as e:
            r["bands"] = {"error": str(e)}
    return rows


#: the frequencies [Hz] of the spectra that explain a candidate's gain
BAND_FREQUENCIES = np.logspace(-1, 2, 600)


def psd(A: np.ndarray, G: np.ndarray, C: np.ndarray, W: float, freq_hz: np.ndarray) -> np.ndarray:
    """The one-sided power spectral density, summed over ``C``'s rows, of ``y = C x`` with
    ``x' = A x + G w`` and ``w`` white of two-sided intensity ``W`` (``E[y^2]`` is its
    integral over ``f > 0``: ``int W |H|^2 d omega / (2 pi) = int 2 W |H|^2 df``)."""
    eye = np.eye(A.shape[0])
    H = np.array([C @ np.linalg.solve(2j * np.pi * f * eye - A, G) for f in freq_hz])
    return 2 * W * np.sum(np.abs(H) ** 2, axis=(1, 2))


def _candidate_screen(spec: SearchSpec, cand, params: dict, measure: str, linear, values, weighting=None):
    """``(screen, (A, B, C, D))``: ``cand``'s screen for ``measure`` and its linear car at ``params``."""
    if values is None:
        linear, values = screen_values(spec)
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    sc = candidate_screen(spec, cand, model, list(params), measure, linear, values, weighting)
    return sc, sc.at(params)


def _spectrum(spec: SearchSpec, cand, params: dict, linear, values) -> np.ndarray:
    """The measure's one-sided power spectral density [unit^2/Hz] at :data:`BAND_FREQUENCIES`
    of ``cand`` at ``params`` (its screen's linear car and road filter)."""
    sc, (A, B, C, D) = _candidate_screen(spec, cand, params, spec.measure, linear, values, spec.weighting)
    Aa, G, Ca, _, _ = sc.augmented(A, B, C, D, sc._erows)
    if sc.weighting is not None:
        Aa, G, Ca = sc.with_filter(Aa, G, Ca)
    return psd(Aa, G, Ca, sc.W, BAND_FREQUENCIES)


def response_to_road(spec: SearchSpec, cand, params: dict, measure: str, freq_hz: np.ndarray, linear=None,
                     values=None) -> np.ndarray:
    """The complex response of ``measure``'s first row (``comfort``: body acceleration,
    ``road_holding``: the first tyre's dynamic load) to a unit road height at the first road
    input, at ``freq_hz``, of ``cand`` at ``params`` (its screen's linear car)."""
    sc, (A, B, C, D) = _candidate_screen(spec, cand, params, measure, linear, values)
    Cm, Dm = sc._rows(A, B, C, D, sc._erows)
    b = B[:, sc.ridx[0]]
    eye = np.eye(A.shape[0])
    return np.array([Cm[0] @ np.linalg.solve(2j * np.pi * f * eye - A, b) + Dm[0, 0] for f in freq_hz])


def winning_bands(ref: np.ndarray, cand: np.ndarray, least: float = 0.05) -> dict:
    """Where a candidate's measure spectrum ``cand`` lies below the conventional ``ref``: the
    bands ``[f_lo, f_hi, share]`` [Hz] it wins and those it loses, ``share`` each band's part of
    the net mean-square change (bands under ``least`` of it left out), and the mean squares
    the spectra integrate to (the screen's own values, to the grid's accuracy)."""
    f = BAND_FREQUENCIES
    d = ref - cand
    seg = np.concatenate([(d[1:] + d[:-1]) / 2 * np.diff(f)])
    total = float(np.sum(np.abs(seg)))
    out: dict = {"wins": [], "loses": [], "mean_square_conventional": float(np.trapezoid(ref, f)),
                 "mean_square": float(np.trapezoid(cand, f))}
    sign = np.sign(seg)
    i = 0
    while i < len(seg):
        j = i
        while j + 1 < len(seg) and sign[j + 1] == sign[i]:
            j += 1
        share = float(np.sum(seg[i:j + 1])) / total if total > 0 else 0.0
        if abs(share) >= least:
            out["wins" if share > 0 else "loses"].append([float(f[i]), float(f[j + 1]), abs(share)])
        i = j + 1
    return out


#: a screen of more candidates than this runs them in worker processes (one per core)
PARALLEL_SCREEN = 24


@dataclass(frozen=True)
class ScreenTask:
    """One candidate's screen at every point, for a worker process (:func:`screen_task`);
    ``spec`` without its list of networks (a 2-2-2 budget's 609 made each task 0.2 MB to send)."""

    key: str
    cand: Candidate
    spec: SearchSpec
    points: tuple


#: a worker process's :func:`screen_values`, per search (the pool lives for one screen; 13 ms a
#: task on the full car, where the 2-2-2 candidates' own screens take 0.2 s)
_WORKER_VALUES: dict = {}


def screen_task(task: ScreenTask) -> dict:
    """``{"key", "rows"}``: the candidate ``task.key``'s screen rows, one per point."""
    sp = task.spec
    key = (str(sp.path), sp.name, sp.model, str(sp.params), sp.node_mass, repr(sorted(sp.options.items())),
           repr(sorted(sp.fixed.items())))
    if key not in _WORKER_VALUES:
        _WORKER_VALUES[key] = screen_values(sp)
    linear, values = _WORKER_VALUES[key]
    return {"key": task.key, "rows": _screen_one(task.spec, task.cand, linear, values, [dict(p) for p in task.points])}


def run_screen_at(spec: SearchSpec, points: list[dict], progress=None, workers: int | None = None,
                  on_conventional=None) -> list[list[dict]]:
    """The screen of every candidate at each of ``points`` (each a dict of fixed parameter
    values [SI] replacing the set's, e.g. the static spring ``{"k": 40e3}``): one ranked row
    list per point, as :func:`run_screen`'s. Each candidate's model and linear functions are
    built once and evaluated at every point. More than :data:`PARALLEL_SCREEN` candidates are
    screened in ``workers`` processes (all cores by default), with a progress line every 10 s;
    there ``on_conventional`` is called in this process with the conventional strut's row at
    the first point as soon as it is screened (the work that needs only it can go on beside)."""
    cands = spec.candidates()
    points = [dict(p) for p in points] or [{}]
    per_point: list[list[dict]] = [[] for _ in points]
    if len(cands) > PARALLEL_SCREEN and (workers is None or workers > 1):
        from damper_casadi.studies.batch import run_tasks

        light = dataclasses.replace(spec, networks=())
        tasks = [ScreenTask(c.label, c, light, tuple(points)) for c in cands]
        say = progress or (lambda s: None)
        say(f"screening {len(cands)} candidates in worker processes")
        def on_row(r):
            for x in r["rows"]:
                say(_progress_line(spec, x))
            if on_conventional is not None and r["rows"][0]["conventional"]:
                on_conventional(r["rows"][0])

        done = run_tasks(tasks, workers=workers, fn=screen_task, heartbeat=say, what="candidate screen",
                         on_row=on_row)
        for res in done:
            for rows, row in zip(per_point, res["rows"]):
                rows.append(row)
    else:
        linear, values = screen_values(spec)
        for cand in cands:
            for rows, row in zip(per_point, _screen_one(spec, cand, linear, values, points)):
                rows.append(row)
                if progress:
                    progress(_progress_line(spec, row))
    out = []
    for rows in per_point:
        conv = next(r for r in rows if r["conventional"])
        for r in rows:
            r["gain_pct"] = 100 * (1 - r["value"] / conv["value"]) if math.isfinite(r["value"]) and \
                math.isfinite(conv["value"]) else float("nan")
        order = sorted(rows, key=lambda r: (not math.isfinite(r["value"]), r["value"]))
        for i, r in enumerate(order, 1):
            r["screen_rank"] = i
        out.append(order)
    return out


def _progress_line(spec: SearchSpec, row: dict) -> str:
    where = ", ".join(f"{k}={_fmt(v)} (SI)" for k, v in row.get("at", {}).items())
    return (f"screen {row['network']:<28} {spec.measure_label} = {row['value']:.6g} {MEASURES[spec.measure][1]} "
            f"({row['status']}){' at ' + where if where else ''}")


def _screen_one(spec: SearchSpec, cand, linear, values, points: list[dict]) -> list[dict]:
    """One candidate's screen rows, one per point (its model and functions built once)."""
    base = {"network": cand.label, "options": dict(cand.options), "conventional": cand.conventional,
            "measure": spec.measure}

    def failed(e: DamperCasadiError) -> dict:
        return {**base, "params": {}, "value": math.inf, "status": f"error: {e}", "at_bound": {}, "units": {}}

    try:
        model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
        bounds = spec.free_of(cand, model)
        held = sorted(set(bounds) & {k for p in points for k in p})
        sc = None if held else candidate_screen(spec, cand, model, list(bounds), spec.measure, linear, values,
                                                spec.weighting)
    except DamperCasadiError as e:
        return [failed(e) for _ in points]
    if held:   # a mistake of the question, not of this candidate: refused before any screening
        raise SearchError(f"--at {', '.join(held)}: network {cand.label} fits it in the screen; screen at "
                          "values of the set's fixed parameters (the static spring k, the masses)")
    out = []
    for point in points:
        try:
            sc.set_values({k: v for k, v in point.items() if k in sc.param_names})
            r = screen_candidate(sc, bounds, spec.starts)
            row = {**base, **r, "units": {k: model.unit(k) for k in bounds},
                   "modes": _screen_modes(sc, r["params"]) if math.isfinite(r["value"]) else []}
            row["in_effect"] = in_effect(row)
        except DamperCasadiError as e:
            row = failed(e)
        if point:
            row["at"] = dict(point)
        out.append(row)
    return out


#: the parameter suffix of each strut option of the bundled models
STRUT_SUFFIXES = {"strut": "", "strut_front": "f", "strut_rear": "r", "heave_front": "hf", "heave_rear": "hr"}


def in_effect(row: dict) -> dict:
    """``{option: strut}`` for each strut of a screen row that its values on bounds make a
    smaller one: a damper or spring on its upper bound acts as a rigid link, an inerter on its
    lower bound (0) is not there (``"nothing"`` where no damper is left in the path)."""
    from damper_casadi.symbolic.networks import parse

    out = {}
    at = row.get("at_bound", {})
    for opt, text in row.get("options", {}).items():
        if opt not in STRUT_SUFFIXES or not isinstance(text, str) or not text:
            continue
        net = parse(text)
        names = net.parameter_names(STRUT_SUFFIXES[opt])
        if len(names) != len(net.wires):
            continue
        rigid = {w.label for w, n in zip(net.wires, names) if w.kind in "ck" and at.get(n) == "upper"}
        removed = {w.label for w, n in zip(net.wires, names) if w.kind == "b" and at.get(n) == "lower"}
        if rigid or removed:
            small = net.reduced(rigid, removed)
            out[opt] = small.text if small is not None else "nothing"
    return out


def candidate_screen(spec: SearchSpec, cand, model, free: list, measure: str, linear, values, weighting=None) -> Screen:
    """``cand``'s screen: its linear car assembled from the conventional candidate's and its
    networks' elements where that is exact (:mod:`damper_casadi.studies.search_assembly`: no
    equations derived per candidate), else derived from ``model``."""
    from damper_casadi.studies.search_assembly import assembled_car

    car = None
    if not cand.conventional and not cand.arb:
        conv = next(c for c in spec.candidates() if c.conventional)
        replaced = {f"c{STRUT_SUFFIXES[o]}" for o, v in cand.options
                    if o in ("strut", "strut_front", "strut_rear") and isinstance(v, str) and v}
        key = (spec.name, spec.model, spec.params, spec.node_mass, repr(linear), repr(sorted(values.items())),
               repr(sorted(spec.options.items())), repr(sorted(spec.fixed.items())))
        car = assembled_car(key, lambda: candidate_model(spec, conv, damper="linear", extra_options=linear,
                                                         values=values)[0], model, replaced)
    return Screen(model, measure, spec.road_class, spec.speed, free, weighting=weighting, car=car)


def _screen_modes(sc: Screen, params: dict) -> list[dict]:
    """The undamped modes (name, Hz) of the screen's linear car with ``params``."""
    from damper_casadi.analysis.modes import modal_analysis

    try:
        M, K = sc.mass_stiffness(params)
        res = modal_analysis(M, K, sc.coordinates, ideal=True)
    except DamperCasadiError:
        return []
    return [{"label": m.label, "f_hz": float(m.freq_hz)} for m in res.modes]


def _model_options(spec: SearchSpec) -> dict:
    from damper_casadi.catalog import resolve_model

    return resolve_model(spec.model).options()


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _linear_options(spec: SearchSpec) -> dict | None:
    return {"tyre_liftoff": False} if "tyre_liftoff" in _model_options(spec) else None


def _lap_options(ps) -> tuple[str, dict]:
    """The lap problem's damper law and its other model options (the search sets the struts,
    and with them the inerters)."""
    return ps.options.get("damper", "linear"), {k: v for k, v in ps.options.items() if k not in ("damper", "inerters")}
