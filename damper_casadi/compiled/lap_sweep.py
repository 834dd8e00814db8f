"""The whole lap and its exact adjoint, each as one compiled C call.

A single-shooting fit evaluates, at every Ipopt iteration, the objective terms' sums over
the lap's N steps and their gradient. Composed in CasADi's virtual machine (``mapaccum``
over a compiled step), each of the N steps is one call from the virtual machine, and the
reverse sweep re-runs the forward sweep to recover the states. Here both sweeps are plain C
loops around two generated functions:

``sweep_step(x, ue, p, h) -> (x_next, c)``
    one step of the integrator and the terms' per-sample contributions ``c`` at its start;
``sweep_vjp(x, ue, p, h, lam, w) -> (lam_prev, g)``
    its vector-Jacobian product: ``lam_prev = (dx_next/dx)' lam + (dc/dx)' w`` and
    ``g = (dx_next/dp)' lam + (dc/dp)' w`` (SX reverse mode, so the step's own forward
    evaluation inside it is the only repetition);

and a hand-written driver (:data:`DRIVER`, or :data:`DRIVER_IMPLICIT` for an implicit step,
compiled with them into one library):

``sweep_forward``
    runs the N steps from ``x0`` and stores every state (``nx (N+1)`` doubles, 1.8 MB for the
    7DOF car on an 80 s lap at 5 ms) and the contributions' sums;
``sweep_adjoint``
    runs the adjoint recursion backwards over the stored states: ``lam_N`` seeded by the
    caller (the last sample's term depends on ``x_N``), ``lam_k = vjp_x(x_k, lam_{k+1}, w)``,
    the parameter gradient summed on the way.

The gradient therefore costs one forward sweep (shared with the objective Ipopt evaluated at
the same point) and one adjoint sweep, with no call from Python or the virtual machine per
step. The library depends on the model, the integrator and the objective terms, not on the
lap's length: it is compiled once per machine into the build cache
(:mod:`damper_casadi.compiled.build`).
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from damper_casadi.compiled.build import open_library
from damper_casadi.emit.dynamics import SX_OPTIONS
from damper_casadi.emit.integrators import STAGE_RESIDUAL_TOL
from damper_casadi.errors import CodegenError


def _driver(name: str) -> str:
    """A C driver template of drivers/ (%-formatted by the build: ``%(nx)d``, ``%(header)s``, ...)."""
    from importlib import resources

    return resources.files("damper_casadi.compiled").joinpath("drivers", name).read_text()


#: the C drivers around the generated step functions (templates in drivers/*.c): the shared
#: head, the forward sweep (explicit and implicit steps), the adjoint, the tangent, the
#: adjoint's tangent and the fused tangent of several directions
DRIVER_HEAD = _driver("head.c")
DRIVER = DRIVER_HEAD + _driver("forward.c")
DRIVER_IMPLICIT = DRIVER_HEAD + _driver("forward_implicit.c")
DRIVER_ADJOINT = _driver("adjoint.c")
DRIVER_TANGENT = _driver("tangent.c")
DRIVER_ADJOINT_TANGENT = _driver("adjoint_tangent.c")
DRIVER_TANGENTS = _driver("tangents.c")


@dataclass(frozen=True)
class ImplicitSweepStep:
    """A sweep step ``(x, ue, p, h) -> (x_next, c)`` whose ``x_next`` is an implicit step
    (:class:`~damper_casadi.emit.integrators.ImplicitStep`) of the model's inputs ``ue[:nu]``,
    and whose contributions ``c = terms(x, ue, p, h)`` are explicit: the sweep's derivatives
    then come from the implicit function theorem at the converged stages, not from the
    iterations that found them."""

    stage: object
    nu: int
    terms: ca.Function


#: the fused tangent sweep carries at most this many directions per call of its generated
#: derivative function (SX forward mode writes every direction out: one function of twenty
#: directions of the spline full car was a C file gcc did not compile in five minutes); more
#: directions are blocks of this many, an implicit step's factorisation computed once per step
#: for all of them (``sweep_fac``)
DIRECTION_BLOCK = 4


def direction_block(directions: int) -> int:
    """The directions per call of a fused tangent sweep of ``directions`` directions."""
    return max(1, min(int(directions), DIRECTION_BLOCK))


def _fused_factorisation(directions: int) -> bool:
    """Whether an implicit fused tangent sweep factorises inside its one block's function
    (``directions`` fit one block: the factorisation and the block share their work, a tangent
    of full7_knee4's four directions 60 -> 55 ms) rather than once per step for several blocks
    (``sweep_fac``)."""
    return 0 < int(directions) <= DIRECTION_BLOCK


def _seeded(p, rows, k: int):
    """The fused tangent's parameter seeds: ``PD`` (len(rows) x k, a symbol) on the parameters
    ``rows`` of ``p`` (None: all of them), and ``PD`` placed in ``p``'s rows (the others
    structural zeros, so the derivative through a fixed parameter is not generated)."""
    if rows is None:
        PD = ca.SX.sym("PD", p.numel(), k)
        return PD, PD
    PD = ca.SX.sym("PD", len(rows), k)
    E = ca.DM(ca.Sparsity.triplet(p.numel(), len(rows), list(rows), list(range(len(rows)))), 1.0)
    return PD, ca.mtimes(ca.SX(E), PD)


def _unrolled_sweep_functions(step, nx, nue, np_, nc, adjoint, tangent, second_order, directions=0,
                              seed_rows=None) -> list:
    """The sweep's functions by reverse and forward mode through the step's own graph."""
    x, ue = ca.SX.sym("x", nx), ca.SX.sym("ue", nue)
    p, h = ca.SX.sym("p", np_), ca.SX.sym("h")
    xn, c = step(x, ue, p, h)
    fns = [ca.Function("sweep_step", [x, ue, p, h], [xn, c], SX_OPTIONS)]
    if directions:
        k = direction_block(directions)
        XD = ca.SX.sym("XD", nx, k)
        PD, PDp = _seeded(p, seed_rows, k)
        jvp = ca.jtimes(ca.vertcat(xn, c), ca.vertcat(x, p), ca.vertcat(XD, PDp))
        fns.append(ca.Function("sweep_jvpn", [x, ue, p, h, XD, PD], [jvp[:nx, :], jvp[nx:, :]], SX_OPTIONS))
    if not adjoint:
        return fns
    lam, w = ca.SX.sym("lam", nx), ca.SX.sym("w", nc)
    vjp = ca.jtimes(ca.vertcat(xn, c), ca.vertcat(x, p), ca.vertcat(lam, w), True)
    fns.append(ca.Function("sweep_vjp", [x, ue, p, h, lam, w], [vjp[:nx], vjp[nx:]], SX_OPTIONS))
    xd, pd = ca.SX.sym("xd", nx), ca.SX.sym("pd", np_)
    if tangent:
        jvp = ca.jtimes(ca.vertcat(xn, c), ca.vertcat(x, p), ca.vertcat(xd, pd))
        fns.append(ca.Function("sweep_jvp", [x, ue, p, h, xd, pd], [jvp[:nx], jvp[nx:]], SX_OPTIONS))
    if second_order:
        lamd, wd = ca.SX.sym("lamd", nx), ca.SX.sym("wd", nc)
        vjp_d = ca.jtimes(vjp, ca.vertcat(x, p, lam, w), ca.vertcat(xd, pd, lamd, wd))
        fns.append(ca.Function("sweep_vjp2", [x, ue, p, h, lam, w, xd, pd, lamd, wd],
                               [vjp[:nx], vjp_d[:nx], vjp_d[nx:]], SX_OPTIONS))
    return fns


def _implicit_sweep_functions(imp: ImplicitSweepStep, nx, nue, np_, nc, adjoint, tangent, second_order,
                              directions=0, seed_rows=None) -> list:
    """The sweep's functions by the implicit function theorem (see :class:`ImplicitSweepStep`),
    every one of them at the stages ``Z`` the forward sweep solved and stored (its last input):

    ``sweep_stage0(x, ue, p, h) -> (Z, r)`` the step's own iterations and their stage residual,
    ``sweep_newton(x, ue, p, h, Z) -> (Z, r)`` one full Newton iteration and a chord step with its
    factorisation (:meth:`~damper_casadi.emit.integrators.ImplicitStep.newton_chord`),
    ``sweep_out(x, ue, p, h, Z) -> (x_next, c)``, and the derivatives: with ``out = [x + Z_2; c]``
    and the stage equations ``G(Z; x, p) = 0``, the tangent ``Zd = -G_Z^{-1} G_t td``
    (``t = (x, p)``), the adjoint ``out_t' s - G_t' mu`` with ``G_Z' mu = out_Z' s``, and the
    second-order sweep the tangent of that adjoint, ``mu`` moving by ``-G_Z^{-T}`` of its
    equation's tangent. One factorisation of ``G_Z`` per function, shared by its solves."""
    st = imp.stage
    x, ue = ca.SX.sym("x", nx), ca.SX.sym("ue", nue)
    p, h = ca.SX.sym("p", np_), ca.SX.sym("h")
    u = ue[: imp.nu]
    Z = ca.SX.sym("Z", st.nz)

    def residual_norm(Zv):
        return ca.mmax(ca.fabs(st.residual(x, u, p, h, Zv)))

    Z0 = st.initial(x, u, p, h)
    Z1 = st.newton_chord(x, u, p, h, Z)
    out = ca.vertcat(st.next_state(x, Z), imp.terms(x, ue, p, h))
    fns = [ca.Function("sweep_stage0", [x, ue, p, h], [Z0, residual_norm(Z0)], SX_OPTIONS),
           ca.Function("sweep_newton", [x, ue, p, h, Z], [Z1, residual_norm(Z1)], SX_OPTIONS),
           ca.Function("sweep_out", [x, ue, p, h, Z], [out[:nx], out[nx:]], SX_OPTIONS)]
    t = ca.vertcat(x, p)
    G = st.residual(x, u, p, h, Z)
    fac = st.factor(x, u, p, h, Z)  # one factorisation for every solve of a derivative function
    if directions:  # the factorisation once per step (sweep_fac), then a block of directions per call
        k = direction_block(directions)
        if _fused_factorisation(directions):  # one block: its function factorises (shared work)
            fac_in, Fs = fac, []
        else:
            F = fac.numbers()
            fns.append(ca.Function("sweep_fac", [x, ue, p, h, Z], [F], SX_OPTIONS))
            Fs = [ca.SX.sym("F", F.sparsity())]  # the same structural zeros: the C functions pass nonzeros
            fac_in = type(fac).of_numbers(fac.n, fac.A, h, Fs[0])
        XD = ca.SX.sym("XD", nx, k)
        PD, PDp = _seeded(p, seed_rows, k)
        TD = ca.vertcat(XD, PDp)
        # G's tangent: in the states from the stages' Jacobians in F, in the parameters by forward
        # mode (the state part through the model was half the function: 189k against 88k
        # instructions a block on the spline full car)
        Gd = fac_in.state_tangent(XD) + ca.jtimes(G, p, PDp)
        ZD = -fac_in.solve(Gd)  # the stages' tangents: the next sweep's first-order predictor
        jvp = ca.jtimes(out, t, TD) + ca.jtimes(out, Z, ZD)
        fns.append(ca.Function("sweep_jvpn", [x, ue, p, h, XD, PD, Z, *Fs], [jvp[:nx, :], jvp[nx:, :], ZD],
                               SX_OPTIONS))
    if not adjoint:
        return fns
    lam, w = ca.SX.sym("lam", nx), ca.SX.sym("w", nc)
    s = ca.vertcat(lam, w)
    mu_s = ca.SX.sym("mu", st.nz)
    V = ca.jtimes(out, t, s, True) - ca.jtimes(G, t, mu_s, True)  # the adjoint at a multiplier mu_s
    mu = fac.solve_t(ca.jtimes(out, Z, s, True))
    vjp = ca.substitute(V, mu_s, mu)
    fns.append(ca.Function("sweep_vjp", [x, ue, p, h, lam, w, Z], [vjp[:nx], vjp[nx:]], SX_OPTIONS))
    xd, pd = ca.SX.sym("xd", nx), ca.SX.sym("pd", np_)
    td = ca.vertcat(xd, pd)
    Zd = -fac.solve(ca.jtimes(G, t, td))
    if tangent:
        jvp = ca.jtimes(out, t, td) + ca.jtimes(out, Z, Zd)
        fns.append(ca.Function("sweep_jvp", [x, ue, p, h, xd, pd, Z], [jvp[:nx], jvp[nx:]], SX_OPTIONS))
    if second_order:
        lamd, wd = ca.SX.sym("lamd", nx), ca.SX.sym("wd", nc)
        R = ca.jtimes(G, Z, mu_s, True) - ca.jtimes(out, Z, s, True)  # mu's equation, G_Z' mu = out_Z' s
        mud = -fac.solve_t(ca.jtimes(R, ca.vertcat(t, s, Z), ca.vertcat(td, lamd, wd, Zd)))
        Vd = ca.jtimes(V, ca.vertcat(t, s, Z, mu_s), ca.vertcat(td, lamd, wd, Zd, mud))
        exprs = ca.substitute([vjp[:nx], Vd[:nx], Vd[nx:]], [mu_s], [mu])
        fns.append(ca.Function("sweep_vjp2", [x, ue, p, h, lam, w, xd, pd, lamd, wd, Z], exprs, SX_OPTIONS))
    return fns


_dp = ctypes.c_void_p  # a double array's address
#: an implicit sweep's stages are solved to this stage residual [state units] (near rounding:
#: the implicit function theorem's derivatives are then the step's own to ~1e-12)
STAGE_TOL = 1e-12
#: full Newton iterations an implicit sweep's step may add to its own before it gives up (and
#: counts the step in ``last_stage_info["unconverged_steps"]``)
STAGE_MAX_ITER = 12
#: a step whose first full iteration from a nearby sweep's stages leaves more than this
#: residual [state units] starts again from its own iterations
GUESS_OK = 1e-6


class _States(np.ndarray):
    """The states of an implicit sweep, with every step's stages as ``.stages`` and their
    stage residuals as ``.residuals``."""

    stages = None
    residuals = None


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class CompiledSweep:
    """The forward (and, with ``adjoint``, the adjoint) sweep of a step function
    ``(x, ue, p, h) -> (x_next, c)`` (SX, or any function CasADi can differentiate), compiled
    into one cached library. Use :func:`compiled_sweep` to share one per process."""

    def __init__(self, step: ca.Function, name: str = "sweep", adjoint: bool = True, second_order: bool = False,
                 tangent: bool = False, implicit: ImplicitSweepStep | None = None, directions: int = 0,
                 cflags: tuple = (), seed_rows=None):
        if step.n_in() != 4 or step.n_out() != 2:
            raise CodegenError("a sweep step takes (x, ue, p, h) and returns (x_next, c)")
        self.nx, self.nue, self.np, self.nc = (step.size1_in(0), step.size1_in(1), step.size1_in(2),
                                               step.size1_out(1))
        self.has_adjoint = adjoint or second_order
        self.second_order = second_order
        self.has_tangent = tangent or second_order
        #: the fused tangent sweep's number of directions (:meth:`tangents`; 0: none)
        self.directions = int(directions)
        #: the parameters the fused tangent sweep's directions may seed (None: every one); the
        #: derivatives through the others are not generated (full7_knee4's four free of its
        #: parameters: 5.9k instructions a step against 9.5k)
        self.seed_rows = None if seed_rows is None else [int(i) for i in seed_rows]
        adjoint = self.has_adjoint
        if implicit is not None:
            fns = _implicit_sweep_functions(implicit, self.nx, self.nue, self.np, self.nc, adjoint,
                                            self.has_tangent, second_order, self.directions, self.seed_rows)
        else:
            fns = _unrolled_sweep_functions(step, self.nx, self.nue, self.np, self.nc, adjoint, self.has_tangent,
                                            second_order, self.directions, self.seed_rows)
        self.implicit = implicit is not None
        self.nz = implicit.stage.nz if self.implicit else 0
        text = DRIVER_IMPLICIT if self.implicit else DRIVER
        if adjoint:
            text += DRIVER_ADJOINT
            if self.has_tangent:
                text += DRIVER_TANGENT
            if second_order:
                text += DRIVER_ADJOINT_TANGENT
        if self.directions:
            text += DRIVER_TANGENTS
        z = self.implicit
        nf, fac_work, fac_call = 0, "", ""  # an implicit step's factorisation, once per step
        if self.directions and z and not _fused_factorisation(self.directions):
            nf = next(f for f in fns if f.name() == "sweep_fac").nnz_out(0)
            fac_work = ("ll fz[4];\n  if (work_of(sweep_fac_work, fz)) return 1;\n"
                        "  for (int i = 0; i < 4; ++i) if (fz[i] > sz[i]) sz[i] = fz[i];")
            fac_call = (f"arg[4] = Z + k * {self.nz}; res[0] = F;\n"
                        "    if (sweep_fac(arg, res, iw, w, 0)) { flag = 3; goto done; }")
        driver = text % {"header": f"{name}.h", "nx": self.nx, "nue": self.nue, "nc": max(self.nc, 1),
                         "np": self.np, "npd": self.np if self.seed_rows is None else len(self.seed_rows),
                         "nz": max(self.nz, 1), "zparam": ", const double* Z" if z else "",
                         "zarg6": f" arg[6] = Z + k * {self.nz};" if z else "",
                         "zarg10": f" arg[10] = Z + k * {self.nz};" if z else "", "guess_ok": GUESS_OK,
                         "ndir": max(self.directions, 1), "nblock": direction_block(self.directions),
                         "nf": nf, "fac_work": fac_work, "fac_call": fac_call,
                         "farg7": " arg[7] = F;" if nf else "",
                         "zdparam": ", double* ZD" if z else "",
                         "readyparam": ", const ll* ready" if z else "",
                         "readywait": ("    if (ready) {\n      ll r;\n"
                                       "      while ((r = __atomic_load_n(ready, __ATOMIC_ACQUIRE)) <= k) {\n"
                                       "        if (r < 0) { flag = 4; goto done; }\n        sched_yield();\n      }\n"
                                       "    }\n") if z else "",
                         "zdres": f" res[2] = zd + c * kb * {self.nz};" if z else "",
                         "zdstore": (f"    if (ZD) memcpy(ZD + k * {self.nz} * nd, zd, sizeof(double) * {self.nz} * nd);\n"
                                     if z else "")}
        lib, self.library, self.cached = open_library(fns, name, lambda path: ctypes.CDLL(str(path)), tuple(cflags),
                                                      extra_sources={"sweep_driver.c": driver})
        zt = [_dp] if z else []
        self._fwd = lib.sweep_forward
        self._fwd.argtypes = [_dp, _dp, _dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp] + (
            [_dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp, _dp] if z else [])
        self._fwd.restype = ctypes.c_int
        if adjoint:
            self._adj = lib.sweep_adjoint
            self._adj.argtypes = [_dp, _dp, _dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp, _dp] + zt
            self._adj.restype = ctypes.c_int
        if self.has_tangent:
            self._tan = lib.sweep_tangent
            self._tan.argtypes = [_dp, _dp, _dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp, _dp, _dp] + zt
            self._tan.restype = ctypes.c_int
        if self.directions:
            self._tans = lib.sweep_tangents
            self._tans.argtypes = [_dp, _dp, _dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp, _dp, _dp] + zt * 3
            self._tans.restype = ctypes.c_int
        if second_order:
            self._adjt = lib.sweep_adjoint_tangent
            self._adjt.argtypes = [_dp, _dp, _dp, _dp, ctypes.c_double, ctypes.c_longlong, _dp, _dp, _dp, _dp, _dp,
                                   _dp, _dp] + zt
            self._adjt.restype = ctypes.c_int
        self._lib = lib
        #: an implicit sweep's last forward: the largest stage residual left [state units], the
        #: full Newton iterations taken over the lap, the steps left above STAGE_TOL
        self.last_stage_info = None

    def forward(self, x0, U, p, h: float, store: bool = False, near=None, progress: int | None = None):
        """Every state ``X`` (nx x N+1) and the contributions' sums over the N steps of ``U``
        (nue x N); with ``store`` also every step's contributions (nc x N). An implicit
        sweep's ``X`` carries every step's stages as ``X.stages`` (nz x N), which its
        derivative sweeps read, and every step's stage residual left as ``X.residuals`` (N);
        ``near``, the ``X`` of a sweep of the same inputs at a nearby point, starts each
        step's Newton iterations from its stages (an NLP's next evaluation: one full iteration
        instead of the step's own and one more). ``progress`` (an implicit sweep: the address
        of a C ``long long``) is set to the steps done as they are written (see
        :meth:`forward_and_tangents`)."""
        return self._run_forward(self._forward_arrays(x0, U, p, h, store, near), progress)

    def _forward_arrays(self, x0, U, p, h: float, store: bool, near):
        """The inputs of a forward sweep, checked, and its outputs allocated."""
        from types import SimpleNamespace

        U = np.asfortranarray(U, dtype=float)
        N = U.shape[1]
        x0 = np.ascontiguousarray(x0, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        if U.shape[0] != self.nue or x0.size != self.nx or p.size != self.np:
            raise CodegenError(f"sweep: inputs {U.shape[0]}x{N}, x0 {x0.size}, p {p.size}; expected {self.nue} "
                               f"rows, {self.nx} states, {self.np} parameters")
        a = SimpleNamespace(x0=x0, U=U, p=p, h=float(h), N=N, store=store, X=np.empty((self.nx, N + 1), order="F"),
                            S=np.zeros(max(self.nc, 1)), C=np.empty((self.nc, N), order="F") if store else None,
                            guess=None)
        if self.implicit:
            a.Z, a.info, a.R = np.empty((self.nz, N), order="F"), np.zeros(3), np.empty(N)
            guess = getattr(near, "stages", None)
            if guess is not None and guess.shape == a.Z.shape:
                a.guess = np.asfortranarray(guess, dtype=float)  # kept alive for the call
            a.X = a.X.view(_States)
            a.X.stages, a.X.residuals = a.Z, a.R
        return a

    def _run_forward(self, a, progress: int | None = None):
        extra = ()
        if self.implicit:
            extra = (_ptr(a.Z), STAGE_TOL, STAGE_MAX_ITER, _ptr(a.info), None if a.guess is None else _ptr(a.guess),
                     _ptr(a.R), progress)
        elif progress is not None:
            raise CodegenError("an explicit sweep's forward has no progress to follow")
        if self._fwd(_ptr(a.x0), _ptr(a.U), _ptr(a.p), a.h, a.N, _ptr(a.X), _ptr(a.S),
                     _ptr(a.C) if a.store else None, *extra) != 0:
            raise CodegenError("sweep_forward failed (out of memory or a step's error flag)")
        if self.implicit:
            self.last_stage_info = {"max_residual": float(a.info[0]), "newton_iterations": int(a.info[1]),
                                    "unconverged_steps": int(a.info[2])}
        return (a.X, a.S[: self.nc], a.C) if a.store else (a.X, a.S[: self.nc])

    def forward_and_tangents(self, x0, U, p, h: float, X0D, PD, store: bool = False, near=None):
        """:meth:`forward` and, on a second thread at the same time, the fused tangent sweep of
        the same point (:meth:`tangents` with ``store`` and ``stages``), each of its steps as soon
        as the forward sweep has written that step's state and stages (an implicit sweep; ctypes
        releases the GIL in both): a point's value and exact Jacobian in about the time of the
        longer of the two. Returns ``(forward's outputs, tangents' outputs)``; the second is
        ``None`` when the forward sweep failed (its error is raised)."""
        import ctypes
        import threading

        if not (self.implicit and self.directions):
            raise CodegenError("forward_and_tangents needs an implicit sweep with its fused tangent sweep")
        a = self._forward_arrays(x0, U, p, h, store, near)
        done = ctypes.c_longlong(0)
        out: dict = {}

        def tangents():
            try:
                out["t"] = self.tangents(a.X, a.U, a.p, a.h, X0D, PD, store=True, stages=True,
                                         ready=ctypes.addressof(done))
            except CodegenError as e:
                out["e"] = e

        th = threading.Thread(target=tangents, name="sweep_tangents", daemon=True)
        th.start()
        try:
            fwd = self._run_forward(a, ctypes.addressof(done))
        except BaseException:
            if done.value >= 0:
                done.value = -1  # (the C sweep stores -1 itself on its own failure)
            raise
        finally:
            th.join()
        if "e" in out:
            raise out["e"]
        return fwd, out["t"]

    def _stages_of(self, X) -> tuple:
        if not self.implicit:
            return ()
        Z = getattr(X, "stages", None)
        if Z is None:
            raise CodegenError("an implicit sweep's derivatives need the states of its own forward sweep "
                               "(X.stages: every step's stage increments)")
        return (_ptr(Z),)

    def adjoint(self, X, U, p, h: float, w, lamN) -> tuple[np.ndarray, np.ndarray]:
        """``(d/dx0, d/dp)`` of ``w' S + lamN' x_N`` over the states ``X`` of :meth:`forward`."""
        if not self.has_adjoint:
            raise CodegenError("this sweep was compiled without its adjoint")
        zs = self._stages_of(X)
        U = np.asfortranarray(U, dtype=float)
        N = U.shape[1]
        X = np.asfortranarray(X, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        w = np.ascontiguousarray(np.resize(np.asarray(w, dtype=float), max(self.nc, 1)))
        lamN = np.ascontiguousarray(lamN, dtype=float)
        lam0, gp = np.empty(self.nx), np.empty(self.np)
        if self._adj(_ptr(X), _ptr(U), _ptr(p), float(h), N, _ptr(w), _ptr(lamN), _ptr(lam0), _ptr(gp), *zs) != 0:
            raise CodegenError("sweep_adjoint failed (out of memory or a step's error flag)")
        return lam0, gp

    def tangent(self, X, U, p, h: float, x0d, pd, store: bool = False):
        """The states' tangents ``Xd`` (nx x N+1) and the sums' tangent along ``(x0d, pd)``;
        with ``store`` also every step's contributions' tangents (nc x N)."""
        if not self.has_tangent:
            raise CodegenError("this sweep was compiled without its tangent sweep")
        zs = self._stages_of(X)
        U, X, p = np.asfortranarray(U, dtype=float), np.asfortranarray(X, dtype=float), np.ascontiguousarray(p, float)
        N = U.shape[1]
        x0d, pd = np.ascontiguousarray(x0d, dtype=float), np.ascontiguousarray(pd, dtype=float)
        Xd = np.empty((self.nx, N + 1), order="F")
        Sd = np.zeros(max(self.nc, 1))
        Cd = np.empty((self.nc, N), order="F") if store else None
        if self._tan(_ptr(X), _ptr(U), _ptr(p), float(h), N, _ptr(x0d), _ptr(pd), _ptr(Xd), _ptr(Sd),
                     _ptr(Cd) if store else None, *zs) != 0:
            raise CodegenError("sweep_tangent failed (out of memory or a step's error flag)")
        return (Xd, Sd[: self.nc], Cd) if store else (Xd, Sd[: self.nc])

    def tangents(self, X, U, p, h: float, X0D, PD, store: bool = False, stages: bool = False,
                 ready: int | None = None):
        """The fused tangent sweep: :meth:`tangent` along the :attr:`directions` columns of
        ``(X0D, PD)`` (nx x n, np x n) in one pass, each step's derivative function called once
        for all of them. Returns the last state's tangents (nx x n) and the sums' (nc x n); with
        ``store`` also every step's contributions' tangents (nc x n x N); with ``stages`` (an
        implicit sweep) last every step's stages' tangents (nz x n x N), from which
        :func:`predicted_stages` starts the next forward sweep. ``ready``: the address of the
        progress of the forward sweep writing ``X`` on another thread
        (:meth:`forward_and_tangents`)."""
        if not self.directions:
            raise CodegenError("this sweep was compiled without its fused tangent sweep (directions=0)")
        zs = self._stages_of(X)
        U, X, p = np.asfortranarray(U, dtype=float), np.asfortranarray(X, dtype=float), np.ascontiguousarray(p, float)
        N, n = U.shape[1], self.directions
        X0D, PD = np.asfortranarray(X0D, dtype=float), np.asfortranarray(PD, dtype=float)
        if X0D.shape != (self.nx, n) or PD.shape != (self.np, n):
            raise CodegenError(f"sweep tangents: seeds {X0D.shape} and {PD.shape}; expected ({self.nx}, {n}) and "
                               f"({self.np}, {n})")
        if self.seed_rows is not None:
            unseeded = np.setdiff1d(np.arange(self.np), self.seed_rows)
            if np.any(PD[unseeded]):
                raise CodegenError(f"sweep tangents: a seed on parameter(s) {unseeded[np.any(PD[unseeded], axis=1)]}, "
                                   f"which this sweep was compiled not to seed (seed_rows {self.seed_rows})")
            PD = np.asfortranarray(PD[self.seed_rows])
        XdN = np.empty((self.nx, n), order="F")
        Sd = np.zeros((max(self.nc, 1), n), order="F")
        Cd = np.empty((self.nc, n, N), order="F") if store else None
        if stages and not self.implicit:
            raise CodegenError("an explicit sweep has no stages to take the tangents of")
        ZD = np.empty((self.nz, n, N), order="F") if stages else None
        if self._tans(_ptr(X), _ptr(U), _ptr(p), float(h), N, _ptr(X0D), _ptr(PD), _ptr(XdN), _ptr(Sd),
                      _ptr(Cd) if store else None, *zs, *((_ptr(ZD) if stages else None, ready) if zs else ())) != 0:
            raise CodegenError("sweep_tangents failed (out of memory, a step's error flag, or its forward sweep's "
                               "failure)")
        Sd = Sd.ravel(order="F")[: self.nc * n].reshape((self.nc, n), order="F")
        return (XdN, Sd) + ((Cd,) if store else ()) + ((ZD,) if stages else ())

    def adjoint_tangent(self, X, Xd, U, p, h: float, w, lamN, pd, wd, lamNd) -> tuple[np.ndarray, np.ndarray]:
        """Forward over adjoint: the tangent of :meth:`adjoint`'s ``(d/dx0, d/dp)`` along the
        states' tangent ``Xd`` (of ``pd``) and the seeds' tangents ``(wd, lamNd)``."""
        self._need_second_order()
        zs = self._stages_of(X)
        U, X, Xd = (np.asfortranarray(a, dtype=float) for a in (U, X, Xd))
        N = U.shape[1]
        p, pd, lamN, lamNd = (np.ascontiguousarray(a, dtype=float) for a in (p, pd, lamN, lamNd))
        w = np.ascontiguousarray(np.resize(np.asarray(w, dtype=float), max(self.nc, 1)))
        wd = np.ascontiguousarray(np.resize(np.asarray(wd, dtype=float), max(self.nc, 1)))
        lam0d, gpd = np.empty(self.nx), np.empty(self.np)
        if self._adjt(_ptr(X), _ptr(Xd), _ptr(U), _ptr(p), float(h), N, _ptr(w), _ptr(lamN), _ptr(pd), _ptr(wd),
                      _ptr(lamNd), _ptr(lam0d), _ptr(gpd), *zs) != 0:
            raise CodegenError("sweep_adjoint_tangent failed (out of memory or a step's error flag)")
        return lam0d, gpd

    def _need_second_order(self):
        if not self.second_order:
            raise CodegenError("this sweep was compiled without its second-order derivatives")


_SWEEPS: dict = {}


def compiled_sweep(step: ca.Function, name: str = "dc_sweep", adjoint: bool = True,
                   second_order: bool = False, cflags: tuple = ()) -> CompiledSweep:
    """One :class:`CompiledSweep` per step function, name, derivative order and compiler flags
    in this process (the step is kept alive with it, so its identity stays unique)."""
    key = (id(step), name, adjoint, second_order, tuple(cflags))
    hit = _SWEEPS.get(key)
    if hit is None or hit[0] is not step:
        hit = _SWEEPS[key] = (step, CompiledSweep(step, name, adjoint, second_order, cflags=tuple(cflags)))
    return hit[1]


#: the sweeps :func:`shared_sweep` keeps in this process (at most this many, the oldest dropped)
SHARED_SWEEPS = 32
_BY_GRAPH: dict = {}


def shared_sweep(step: ca.Function, name: str, implicit_of=None, **options) -> CompiledSweep:
    """One :class:`CompiledSweep` per step graph in this process.

    The sweep of ``step`` (``CompiledSweep(step, name, implicit=implicit_of(), **options)``),
    kept per the step's whole graph (its serialisation), name, options and whether its
    derivatives are implicit: the next fit of the same model, integrator and objective in this
    process (a multi-start's next start, a sweep's next point: the parameters are the step's
    inputs, not part of its graph) reuses it instead of forming its derivative functions again
    (0.3-1 s on the full car). ``implicit_of`` makes the step's
    :class:`ImplicitSweepStep` (called on a miss only; ``None``: the unrolled step's
    derivatives); it must follow from the same model, integrator and Newton settings as
    ``step``, so that the graph names it."""
    key = (name, step.serialize(), implicit_of is not None, tuple(sorted(options.items())))
    hit = _BY_GRAPH.pop(key, None)
    if hit is None:
        hit = CompiledSweep(step, name, implicit=implicit_of() if implicit_of is not None else None, **options)
    _BY_GRAPH[key] = hit  # the newest last
    while len(_BY_GRAPH) > SHARED_SWEEPS:
        _BY_GRAPH.pop(next(iter(_BY_GRAPH)))
    return hit


class SweepCallback(ca.Callback):
    """``(p, x0) -> (S, x_N)`` of a fixed input sequence as a CasADi function with exact
    derivatives evaluated by :class:`CompiledSweep`: reverse (one adjoint sweep per
    direction), and, when the sweep has its second-order functions, forward (one tangent
    sweep per direction) and forward over reverse, which is how CasADi builds the exact
    Hessian of the NLP (one tangent and one second-order adjoint sweep per free parameter,
    the directions shared between two threads: ``ctypes`` releases the GIL during a sweep).

    The states of the last forward sweep are kept, so the gradient at the point Ipopt just
    evaluated costs one adjoint sweep."""

    def __init__(self, sweep: CompiledSweep, U, h: float, name: str = "lap_sweep", threads: int = 2,
                 store: bool = False):
        ca.Callback.__init__(self)
        self.sweep, self.U, self.h = sweep, np.asfortranarray(U, dtype=float), float(h)
        self.store = store  # keep every step's outputs (and their tangents): see :meth:`stored`
        self._C = None
        self.threads = max(int(threads), 1)
        self._key = None
        self._X = self._S = None
        self._tangents: dict = {}
        self._lock = threading.Lock()
        self.forward_calls = self.adjoint_calls = self.tangent_calls = self.second_order_calls = 0
        #: forward sweeps with a step left above STAGE_RESIDUAL_TOL (reported as NaN to Ipopt)
        self.unconverged_evaluations = 0
        self._good = None  # the last forward sweep whose every step converged
        #: the stage information of this callback's last forward sweep (its compiled sweep's
        #: ``last_stage_info`` then: a sweep is shared by the fits of one step graph)
        self.last_stage_info = None
        self._derivatives = []  # the derivative callbacks CasADi asked for, kept alive
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 2

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.sweep.np if i == 0 else self.sweep.nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.sweep.nc if i == 0 else self.sweep.nx, 1)

    @staticmethod
    def _key_of(*arrays) -> bytes:
        return b"|".join(np.asarray(a, dtype=float).tobytes() for a in arrays)

    def states(self, p, x0):
        """(X, S) at ``(p, x0)``, from the last sweep when it was at the same point."""
        p = np.asarray(p, dtype=float).ravel()
        x0 = np.asarray(x0, dtype=float).ravel()
        key = self._key_of(p, x0)
        with self._lock:
            if key != self._key:
                # an implicit sweep's steps start from the last sweep's stages (the NLP moves a little)
                out = self._forward_at(p, x0)
                self._X, self._S = out[0], out[1]
                self._C = out[2] if self.store else None
                info = self.last_stage_info = self.sweep.last_stage_info
                if info is not None and not info["max_residual"] <= STAGE_RESIDUAL_TOL:
                    # a step whose Newton iterations do not converge is not the model's step: the
                    # point is an evaluation error (Ipopt cuts its step back), not a value the
                    # optimiser may exploit, and its stages start no later sweep
                    self._S = np.full_like(self._S, np.nan)
                    self.unconverged_evaluations += 1
                else:
                    self._good = self._X
                self._key = key
                self._tangents = {}
                self.forward_calls += 1
            return self._X, self._S

    def _near(self, p):
        """The states whose stages start the next forward sweep's steps at ``p``: the last
        sweep's whose every step converged."""
        return self._good

    def _forward_at(self, p, x0):
        """The forward sweep at ``(p, x0)`` (:meth:`states` holds the lock)."""
        return self.sweep.forward(x0, self.U, p, self.h, store=self.store, near=self._near(p))

    def tangent(self, p, x0, pd, x0d):
        """(Xd, Sd) along one direction, kept for the forward-over-reverse call that follows."""
        X, _ = self.states(p, x0)
        key = self._key_of(pd, x0d)
        hit = self._tangents.get(key)
        if hit is None:
            hit = self.sweep.tangent(X, self.U, p, self.h, x0d, pd, store=self.store)
            with self._lock:
                self._tangents[key] = hit
                self.tangent_calls += 1
        return hit

    def map_directions(self, fn, n: int) -> list:
        """``[fn(j) for j in range(n)]``, on :attr:`threads` threads when there are several."""
        if n <= 1 or self.threads <= 1:
            return [fn(j) for j in range(n)]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(self.threads, n)) as ex:
            return list(ex.map(fn, range(n)))

    def eval(self, arg):
        X, S = self.states(arg[0], arg[1])
        return [ca.DM(S), ca.DM(X[:, -1])]

    def has_reverse(self, nadj):
        return True

    def get_reverse(self, nadj, name, inames, onames, opts):
        cb = _SweepReverse(self, nadj, name)
        self._derivatives.append(cb)
        return cb

    def stored(self, p, x0) -> np.ndarray:
        """Every step's outputs (nc x N) at ``(p, x0)`` (``store`` sweeps)."""
        self.states(p, x0)
        return self._C

    def has_forward(self, nfwd):
        return self.sweep.second_order

    def get_forward(self, nfwd, name, inames, onames, opts):
        cb = _SweepForward(self, nfwd, name)
        self._derivatives.append(cb)
        return cb


def _columns(a, rows: int, cols: int) -> np.ndarray:
    return np.asarray(a, dtype=float).reshape((rows, cols), order="F")


class _Derivative(ca.Callback):
    """A derivative of :class:`SweepCallback` as a CasADi function: dense inputs and outputs
    of the shapes :meth:`shapes` gives ((rows, columns) each)."""

    def __init__(self, parent: SweepCallback, name: str, **directions):
        ca.Callback.__init__(self)
        self.parent = parent
        for k, v in directions.items():
            setattr(self, k, v)
        self._in, self._out = self.shapes(parent.sweep)
        self.construct(name, {"enable_fd": False})

    def shapes(self, sw) -> tuple[list, list]:
        raise NotImplementedError

    def get_n_in(self):
        return len(self._in)

    def get_n_out(self):
        return len(self._out)

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(*self._in[i])

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self._out[i])


class _SweepForward(_Derivative):
    """The forward derivative of :class:`SweepCallback`: inputs (p, x0, S, x_N, dp, dx0),
    outputs (dS, dx_N); ``nfwd`` directions side by side."""

    def __init__(self, parent: SweepCallback, nfwd: int, name: str):
        super().__init__(parent, name, nfwd=nfwd)

    def shapes(self, sw):
        f = self.nfwd
        return ([(sw.np, 1), (sw.nx, 1), (sw.nc, 1), (sw.nx, 1), (sw.np, f), (sw.nx, f)],
                [(sw.nc, f), (sw.nx, f)])

    def eval(self, arg):
        par, sw = self.parent, self.parent.sweep
        p, x0 = np.asarray(arg[0], float).ravel(), np.asarray(arg[1], float).ravel()
        pd, x0d = _columns(arg[4], sw.np, self.nfwd), _columns(arg[5], sw.nx, self.nfwd)
        par.states(p, x0)
        out = par.map_directions(lambda j: par.tangent(p, x0, pd[:, j], x0d[:, j]), self.nfwd)
        Sd = np.column_stack([o[1] for o in out]) if out else np.zeros((sw.nc, 0))
        xNd = np.column_stack([o[0][:, -1] for o in out]) if out else np.zeros((sw.nx, 0))
        return [ca.DM(Sd), ca.DM(xNd)]


class _SweepReverse(_Derivative):
    """The reverse derivative of :class:`SweepCallback`: inputs (p, x0, S, x_N, adj_S, adj_x_N),
    outputs (adj_p, adj_x0); ``nadj`` directions side by side."""

    def __init__(self, parent: SweepCallback, nadj: int, name: str):
        super().__init__(parent, name, nadj=nadj)

    def shapes(self, sw):
        a = self.nadj
        return ([(sw.np, 1), (sw.nx, 1), (sw.nc, 1), (sw.nx, 1), (sw.nc, a), (sw.nx, a)], [(sw.np, a), (sw.nx, a)])

    def eval(self, arg):
        par, sw = self.parent, self.parent.sweep
        X, _ = par.states(arg[0], arg[1])
        p = np.asarray(arg[0], dtype=float).ravel()
        wS, lN = _columns(arg[4], sw.nc, self.nadj), _columns(arg[5], sw.nx, self.nadj)
        gp = np.zeros((sw.np, self.nadj))
        gx = np.zeros((sw.nx, self.nadj))

        def one(j):
            if not (wS[:, j].any() or lN[:, j].any()):
                return None
            return sw.adjoint(X, par.U, p, par.h, wS[:, j], lN[:, j])

        for j, r in enumerate(par.map_directions(one, self.nadj)):
            if r is not None:
                gx[:, j], gp[:, j] = r
                par.adjoint_calls += 1
        return [ca.DM(gp), ca.DM(gx)]

    def has_forward(self, nfwd):
        return self.parent.sweep.second_order

    def get_forward(self, nfwd, name, inames, onames, opts):
        cb = _SweepReverseForward(self.parent, self.nadj, nfwd, name)
        self.parent._derivatives.append(cb)
        return cb


class _SweepReverseForward(_Derivative):
    """Forward over reverse of :class:`SweepCallback` (Hessian-vector products): inputs the
    reverse function's six inputs, its two outputs and a forward seed of each input; outputs
    the forward derivatives of (adj_p, adj_x0). ``nadj`` reverse and ``nfwd`` forward
    directions."""

    def __init__(self, parent: SweepCallback, nadj: int, nfwd: int, name: str):
        super().__init__(parent, name, nadj=nadj, nfwd=nfwd)

    def shapes(self, sw):
        a, f = self.nadj, self.nfwd
        nominal = [(sw.np, 1), (sw.nx, 1), (sw.nc, 1), (sw.nx, 1), (sw.nc, a), (sw.nx, a)]
        outputs = [(sw.np, a), (sw.nx, a)]
        seeds = [(sw.np, f), (sw.nx, f), (sw.nc, f), (sw.nx, f), (sw.nc, a * f), (sw.nx, a * f)]
        return nominal + outputs + seeds, [(sw.np, a * f), (sw.nx, a * f)]

    def eval(self, arg):
        par, sw, a, f = self.parent, self.parent.sweep, self.nadj, self.nfwd
        p, x0 = np.asarray(arg[0], float).ravel(), np.asarray(arg[1], float).ravel()
        X, _ = par.states(p, x0)
        wS, lN = _columns(arg[4], sw.nc, a), _columns(arg[5], sw.nx, a)
        pd, x0d = _columns(arg[8], sw.np, f), _columns(arg[9], sw.nx, f)
        wSd, lNd = _columns(arg[12], sw.nc, a * f), _columns(arg[13], sw.nx, a * f)

        def one(k):
            j, i = divmod(k, a)  # forward direction j, reverse direction i: column j * a + i
            Xd = par.tangent(p, x0, pd[:, j], x0d[:, j])[0]
            return sw.adjoint_tangent(X, Xd, par.U, p, par.h, wS[:, i], lN[:, i], pd[:, j], wSd[:, k], lNd[:, k])

        out = par.map_directions(one, a * f)
        par.second_order_calls += len(out)
        gpd = np.column_stack([o[1] for o in out]) if out else np.zeros((sw.np, 0))
        gxd = np.column_stack([o[0] for o in out]) if out else np.zeros((sw.nx, 0))
        return [ca.DM(gpd), ca.DM(gxd)]


class GaussNewtonSweep(SweepCallback):
    """``(p, x0) -> (S, x_N)`` as :class:`SweepCallback`, for sums ``S_t`` that are sums of
    squares of per-sample residuals ``r_t`` (stored rows of the step's outputs): every
    derivative comes from one fused tangent sweep per point (:meth:`CompiledSweep.tangents`,
    a direction per free parameter), the first ones exact (``dS_t``, ``dx_N``: the gradient
    without an adjoint sweep) and the second the Gauss-Newton ones,
    ``d2 S_t = 2 sum_i dr_ti' dr_ti`` (the residuals' own curvature and ``x_N``'s dropped).

    Only the free parameters ``free_idx`` of ``p`` move (the NLP's ``p`` is the model's
    parameter vector with the free ones in place), and ``x0`` is a constant of the NLP: a seed
    on anything else is refused, and the derivatives with respect to the fixed parameters and
    to ``x0`` are NaN (nothing reads them; a use would be loud, not silently wrong).

    Parameters
    ----------
    sweep : CompiledSweep
        Compiled with ``directions = len(free_idx)``; its outputs' first ``len(residuals)`` rows
        are the sums' contributions.
    residuals : list of list of int
        For each sum ``t``, the rows of the step's outputs holding its residuals.
    """

    def __init__(self, sweep: CompiledSweep, U, h: float, free_idx, residuals, name: str = "lap_sweep_gn",
                 structured: bool = True, threads: int = 1):
        if sweep.directions != len(free_idx):
            raise CodegenError(f"a Gauss-Newton sweep needs a fused tangent sweep of {len(free_idx)} directions, "
                               f"not {sweep.directions}")
        self.free_idx = np.asarray(free_idx, dtype=int)
        self.residual_rows = [np.asarray(r, dtype=int) for r in residuals]
        self.nout = len(self.residual_rows)
        self._jac_key = self._jac = None
        self.jacobian_calls = 0
        #: add NL2SOL's structured secant approximation of the residuals' curvature to J'J
        self.structured = structured
        self._history = None
        self._predictor = None  # (X, its stages' tangents, the free parameters) at the last Jacobian
        self._raw = None  # (point, the fused tangent sweep's outputs) of the last pipelined forward sweep
        super().__init__(sweep, U, h, name=name, threads=threads, store=True)
        #: every forward sweep of an implicit step runs its point's fused tangent sweep beside it
        #: on a second thread (:meth:`CompiledSweep.forward_and_tangents`), with two threads
        self.pipelined = bool(sweep.implicit and self.threads >= 2)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.nout if i == 0 else self.sweep.nx, 1)

    def eval(self, arg):
        X, S = self.states(arg[0], arg[1])
        return [ca.DM(S[: self.nout]), ca.DM(X[:, -1])]

    def has_forward(self, nfwd):
        return True

    def get_forward(self, nfwd, name, inames, onames, opts):
        cb = _GaussNewtonForward(self, nfwd, name)
        self._derivatives.append(cb)
        return cb

    def get_reverse(self, nadj, name, inames, onames, opts):
        cb = _GaussNewtonReverse(self, nadj, name)
        self._derivatives.append(cb)
        return cb

    def _seeds(self):
        """The fused tangent sweep's seeds: a unit direction per free parameter."""
        sw, n = self.sweep, len(self.free_idx)
        PD = np.zeros((sw.np, n), order="F")
        PD[self.free_idx, np.arange(n)] = 1.0
        return np.zeros((sw.nx, n), order="F"), PD

    def _forward_at(self, p, x0):
        if not self.pipelined:
            return super()._forward_at(p, x0)
        fwd, tan = self.sweep.forward_and_tangents(x0, self.U, p, self.h, *self._seeds(), store=True,
                                                   near=self._near(p))
        self._raw = (self._key_of(p, x0), tan)
        return fwd

    def jacobian(self, p, x0):
        """``(dS, dx_N, G)`` at ``(p, x0)`` along the free parameters: the sums' derivatives
        (nout x n), the last state's (nx x n) and each sum's Gauss-Newton matrix
        ``2 J_t' J_t`` (nout x n x n), from one fused tangent sweep (kept for the point; a
        pipelined callback's ran beside the point's forward sweep)."""
        X, _ = self.states(p, x0)
        with self._lock:
            if self._jac_key != self._key:
                sw = self.sweep
                pv = np.asarray(p, dtype=float).ravel()
                if self._raw is not None and self._raw[0] == self._key:
                    out = self._raw[1]
                else:
                    out = sw.tangents(X, self.U, pv, self.h, *self._seeds(), store=True, stages=sw.implicit)
                XdN, Sd, Cd = out[:3]
                if sw.implicit and np.isfinite(self._S).all():
                    self._predictor = (X, out[3], pv[self.free_idx].copy())
                Js = [Cd[rows] for rows in self.residual_rows]
                G = np.stack([2.0 * np.einsum("ijk,ilk->jl", J, J) for J in Js])
                if self.structured:
                    G = G + 2.0 * self._secant(pv[self.free_idx], Js, Sd[: self.nout])
                self._jac, self._jac_key = (Sd[: self.nout], XdN, G), self._key
                self.jacobian_calls += 1
            return self._jac

    def reset(self) -> None:
        """Forget the structured secant's history (a new solve starts from Gauss-Newton) and
        the stages' predictor (a new solve starts elsewhere)."""
        self._history = None
        self._predictor = None

    def _near(self, p):
        """The stages predicted to first order from the last Jacobian's point (its stages and
        their tangents, :func:`predicted_stages`), where there is one; else the last converged
        sweep's. From an Ipopt step of 1-5 % the predicted stages take one full Newton
        iteration a step where the last sweep's take two, and a forward sweep half the time."""
        if self._predictor is None:
            return self._good
        X, ZD, a = self._predictor
        return predicted_stages(X, ZD, np.asarray(p, dtype=float)[self.free_idx] - a)

    def _secant(self, a, Js, Sd) -> np.ndarray:
        """Each sum's approximation ``B_t`` of the residuals' own curvature ``sum_i r_ti H(r_ti)``
        (the term Gauss-Newton drops), updated from the last point's Jacobian as NL2SOL does
        (Dennis, Gay & Welsch 1981): ``B s = (J_new - J_old)' r_new`` with ``s`` the step, sized
        and symmetric rank two, skipped where the step's curvature ``y's`` is not positive."""
        C = self._C
        rs = [C[rows] for rows in self.residual_rows]
        g = 0.5 * Sd  # J_t' r_t per sum (n each)
        hist = self._history
        B = np.zeros((self.nout, len(a), len(a))) if hist is None else hist[3].copy()
        if hist is not None:
            a0, J0s, g0, _ = hist
            s = a - a0
            for t in range(self.nout):
                ysharp = g[t] - np.einsum("ijk,ik->j", J0s[t], rs[t])  # (J_new - J_old)' r_new
                B[t] = secant_update(B[t], s, g[t] - g0[t], ysharp)
        self._history = (a.copy(), [J.copy() for J in Js], g.copy(), B)
        return B


    def free_seeds(self, pd, x0d) -> np.ndarray:
        """The free parameters' components of the parameter seeds ``pd`` (np x k); a seed on
        a fixed parameter or on ``x0`` is refused (see the class)."""
        fixed = np.ones(self.sweep.np, dtype=bool)
        fixed[self.free_idx] = False
        if np.any(pd[fixed]) or np.any(x0d):
            raise CodegenError("a Gauss-Newton sweep is differentiated along its free parameters only (a seed on "
                               "a fixed parameter or the initial state)")
        return pd[self.free_idx]

    def scatter(self, g) -> np.ndarray:
        """A gradient along the free parameters (n x k) as one along ``p`` (np x k), NaN on the
        fixed parameters."""
        out = np.full((self.sweep.np, g.shape[1]), np.nan)
        out[self.free_idx] = g
        return out


def predicted_stages(X, ZD, d):
    """Every step's stages at a point ``d`` away (along the fused sweep's directions) from the
    forward sweep ``X`` whose stages' tangents :meth:`CompiledSweep.tangents` gave as ``ZD``
    (nz x n x N): ``Z + ZD d``, to first order, as the ``near`` of the next forward sweep
    (an object with the ``stages`` it reads)."""
    from types import SimpleNamespace

    return SimpleNamespace(stages=np.asfortranarray(X.stages + np.einsum("znk,n->zk", ZD, np.asarray(d, float))))


def secant_update(B: np.ndarray, s: np.ndarray, y: np.ndarray, ysharp: np.ndarray) -> np.ndarray:
    """NL2SOL's update of the residuals' curvature ``B`` (Dennis, Gay & Welsch 1981, Eq. 3.4
    with its sizing): ``B`` scaled by ``min(1, |s' y#| / s' B s)``, then the symmetric rank-two
    correction that makes ``B_new s = y#``, where ``s`` is the step, ``y`` the change of the
    gradient ``J' r`` and ``y# = (J_new - J_old)' r_new``. Unchanged where ``s' y`` is not
    positive (no curvature along the step to learn from)."""
    sy = float(s @ y)
    if not np.isfinite(sy) or not sy > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
        return B
    sBs = float(s @ B @ s)
    if sBs > 0:
        B = B * min(1.0, abs(float(s @ ysharp)) / sBs)
    v = ysharp - B @ s
    return B + (np.outer(v, y) + np.outer(y, v)) / sy - float(v @ s) * np.outer(y, y) / sy ** 2


class _GaussNewtonForward(_Derivative):
    """The forward derivative of :class:`GaussNewtonSweep` (inputs and outputs as
    :class:`_SweepForward`): exact, from its Jacobian."""

    def __init__(self, parent: GaussNewtonSweep, nfwd: int, name: str):
        super().__init__(parent, name, nfwd=nfwd)

    def shapes(self, sw):
        f, no = self.nfwd, self.parent.nout
        return ([(sw.np, 1), (sw.nx, 1), (no, 1), (sw.nx, 1), (sw.np, f), (sw.nx, f)], [(no, f), (sw.nx, f)])

    def eval(self, arg):
        par, sw = self.parent, self.parent.sweep
        a = par.free_seeds(_columns(arg[4], sw.np, self.nfwd), _columns(arg[5], sw.nx, self.nfwd))
        Sd, XdN, _ = par.jacobian(arg[0], arg[1])
        return [ca.DM(Sd @ a), ca.DM(XdN @ a)]


class _GaussNewtonReverse(_Derivative):
    """The reverse derivative of :class:`GaussNewtonSweep` (inputs and outputs as
    :class:`_SweepReverse`): exact along the free parameters, from its Jacobian (no adjoint
    sweep)."""

    def __init__(self, parent: GaussNewtonSweep, nadj: int, name: str):
        super().__init__(parent, name, nadj=nadj)

    def shapes(self, sw):
        a, no = self.nadj, self.parent.nout
        return ([(sw.np, 1), (sw.nx, 1), (no, 1), (sw.nx, 1), (no, a), (sw.nx, a)], [(sw.np, a), (sw.nx, a)])

    def eval(self, arg):
        par, sw = self.parent, self.parent.sweep
        wS, lN = _columns(arg[4], par.nout, self.nadj), _columns(arg[5], sw.nx, self.nadj)
        Sd, XdN, _ = par.jacobian(arg[0], arg[1])
        par.adjoint_calls += self.nadj
        return [ca.DM(par.scatter(Sd.T @ wS + XdN.T @ lN)), ca.DM(np.full((sw.nx, self.nadj), np.nan))]

    def has_forward(self, nfwd):
        return True

    def get_forward(self, nfwd, name, inames, onames, opts):
        cb = _GaussNewtonReverseForward(self.parent, self.nadj, nfwd, name)
        self.parent._derivatives.append(cb)
        return cb


class _GaussNewtonReverseForward(_Derivative):
    """Forward over reverse of :class:`GaussNewtonSweep` (inputs and outputs as
    :class:`_SweepReverseForward`): the Gauss-Newton Hessian-vector products
    ``sum_t wS_t G_t a + dS' wSd + dx_N' lNd``."""

    def __init__(self, parent: GaussNewtonSweep, nadj: int, nfwd: int, name: str):
        super().__init__(parent, name, nadj=nadj, nfwd=nfwd)

    def shapes(self, sw):
        a, f, no = self.nadj, self.nfwd, self.parent.nout
        nominal = [(sw.np, 1), (sw.nx, 1), (no, 1), (sw.nx, 1), (no, a), (sw.nx, a)]
        outputs = [(sw.np, a), (sw.nx, a)]
        seeds = [(sw.np, f), (sw.nx, f), (no, f), (sw.nx, f), (no, a * f), (sw.nx, a * f)]
        return nominal + outputs + seeds, [(sw.np, a * f), (sw.nx, a * f)]

    def eval(self, arg):
        par, sw, a, f, no = self.parent, self.parent.sweep, self.nadj, self.nfwd, self.parent.nout
        wS = _columns(arg[4], no, a)
        d = par.free_seeds(_columns(arg[8], sw.np, f), _columns(arg[9], sw.nx, f))
        wSd, lNd = _columns(arg[12], no, a * f), _columns(arg[13], sw.nx, a * f)
        Sd, XdN, G = par.jacobian(arg[0], arg[1])
        out = np.empty((len(par.free_idx), a * f))
        for k in range(a * f):
            j, i = divmod(k, a)  # forward direction j, reverse direction i: column j * a + i
            out[:, k] = np.einsum("t,tmn,n->m", wS[:, i], G, d[:, j]) + Sd.T @ wSd[:, k] + XdN.T @ lNd[:, k]
        par.second_order_calls += a * f
        return [ca.DM(par.scatter(out)), ca.DM(np.full((sw.nx, a * f), np.nan))]


class StoredOutputs(ca.Callback):
    """``(p, x0) -> Y``: rows ``rows`` of every step's outputs of a ``store`` :class:`SweepCallback`
    (per-sample constraint outputs such as the springs' deflections), with a forward derivative
    from the tangent sweeps (one per direction: CasADi takes the Jacobian of ``len(rows) * N``
    rows in a few free parameters in forward mode)."""

    def __init__(self, parent: SweepCallback, rows, name: str = "lap_outputs"):
        ca.Callback.__init__(self)
        if not (parent.store and parent.sweep.has_tangent):
            raise CodegenError("stored outputs need a sweep that keeps them and has its tangent sweep")
        self.parent, self.rows = parent, list(rows)
        self.N = parent.U.shape[1]
        self._derivatives = []
        self.construct(name, {"enable_fd": False})

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.parent.sweep.np if i == 0 else self.parent.sweep.nx, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(len(self.rows), self.N)

    def eval(self, arg):
        return [ca.DM(self.parent.stored(arg[0], arg[1])[self.rows, :])]

    def has_forward(self, nfwd):
        return True

    def get_forward(self, nfwd, name, inames, onames, opts):
        cb = _StoredForward(self, nfwd, name)
        self._derivatives.append(cb)
        return cb


class _StoredForward(_Derivative):
    """The forward derivative of :class:`StoredOutputs`: inputs (p, x0, Y, dp, dx0), output dY
    (``nfwd`` directions side by side)."""

    def __init__(self, outputs: StoredOutputs, nfwd: int, name: str):
        self.outputs = outputs
        super().__init__(outputs.parent, name, nfwd=nfwd)

    def shapes(self, sw):
        f, r, N = self.nfwd, len(self.outputs.rows), self.outputs.N
        return [(sw.np, 1), (sw.nx, 1), (r, N), (sw.np, f), (sw.nx, f)], [(r, N * f)]

    def eval(self, arg):
        par, sw = self.parent, self.parent.sweep
        p, x0 = np.asarray(arg[0], float).ravel(), np.asarray(arg[1], float).ravel()
        pd, x0d = _columns(arg[3], sw.np, self.nfwd), _columns(arg[4], sw.nx, self.nfwd)
        par.states(p, x0)
        out = par.map_directions(lambda j: par.tangent(p, x0, pd[:, j], x0d[:, j]), self.nfwd)
        rows = self.outputs.rows
        Yd = np.hstack([o[2][rows, :] for o in out]) if out else np.zeros((len(rows), 0))
        return [ca.DM(Yd)]
