"""Fixed-step integrators of a model's ODE as CasADi SX functions ``(x, u, p, h) -> x_next``
(the input held constant over the step), all differentiable and code-generable.

``rk4``
    the classical explicit Runge-Kutta method, order 4. Cheap and accurate, but only
    conditionally stable: the fits refuse damping bounds that put ``|lambda| h`` past 1.5.
``radau2``
    the two-stage Radau IIA collocation method: order 3, A- and L-stable and stiffly accurate
    (the step ends on its last stage, so a very stiff mode is damped out in one step, as the
    physics does, instead of ringing). Its stage equations (2 nx unknowns) are solved by a fixed
    number of Newton iterations (the Jacobian at the step's start, or at every iterate), so the
    step is one fixed SX graph with exact derivatives through the iterations.
``sdirk2``
    Alexander's two-stage singly diagonally implicit method: order 2, L-stable, stiffly
    accurate; two nx-sized solves with one matrix per step, cheaper than ``radau2`` and one
    order less accurate.

Why ``radau2`` is the implicit default: at 5 ms and 1500 N*s/m its error in the full car's
``||dW||`` over 10 s is 365 times below ``sdirk2``'s (order 3 against 2; 3.5e-7 against 1.3e-4),
at 12 kN*s/m the two are alike (2.1e-4, 1.9e-4), for 1.7 times the cost (a compiled step is 3.3
times RK4's against 1.9; ``benchmarks/bench_integrators.py``); the trapezoidal rule is A- but not L-stable (a stiff
over-damped node rings at -1 per step) and BDF2 needs a start-up step and past states, which
multiple shooting cuts. Both implicit methods see the smooth tyre lift-off and the tanh
knee as smooth nonlinearities. With a linear damper (even 12 kN*s/m per corner) the simplified
Newton iteration, its Jacobian frozen at the step's start, contracts by a factor of 20-60 per
iteration at 5 ms on the full car, so three iterations leave a stage residual near 1e-7 of the
state. It does not contract where a knee damper with c2 far from c1 crosses its knee inside a
step: at c2/c1 = 1000 the residual reaches 1e-2 whatever the count. ``jacobian="full"`` takes the
Jacobian at every iterate (three times the graph): four iterations leave 1e-10 there.
:func:`damper_casadi.simulate.simulate` uses it and monitors the residual; the fits keep the
frozen iteration in their NLP and check their optimum against the converged step.

Each Newton system is reduced before it is solved: with ``x = [q; v]`` the Jacobian is
``[[0, I], [Jq, Jv]]``, so eliminating the position increments leaves the velocity increments
alone (half the unknowns, an eighth of the elimination work).
"""

from __future__ import annotations

import functools
import math

import casadi as ca

from damper_casadi.errors import DamperCasadiError

INTEGRATORS = ("rk4", "radau2", "sdirk2")
IMPLICIT = ("radau2", "sdirk2")
#: simplified Newton iterations per step of an implicit method
DEFAULT_NEWTON = 3
#: where an implicit step's Newton iterations take the Jacobian: at the step's start (one per
#: step, the fits' default: cheap exact derivatives) or at every iterate (full Newton: converges
#: where a knee damper crosses its knee inside a step, at three times the graph)
NEWTON_JACOBIANS = ("frozen", "full")
#: full Newton iterations per step where a simulation asks for a converged implicit step: a knee
#: crossed at c2/c1 = 1000 inside a 5 ms step leaves a stage residual of 1e-10 after four
FULL_NEWTON = 4
#: chord steps after each full Newton iteration of a compiled sweep (ImplicitStep.newton_chord)
CHORD_STEPS = 1
#: the largest stage residual [state units] a simulation accepts from an implicit step
STAGE_RESIDUAL_TOL = 1e-6


#: the Butcher matrices of the two implicit methods: both are two-stage Runge-Kutta methods
#: with stage equations ``Z_i = h sum_k A_ik f(x + Z_k)``, stiffly accurate (``x_next = x + Z_2``)
TABLEAUX = {
    "radau2": ((5.0 / 12.0, -1.0 / 12.0), (3.0 / 4.0, 1.0 / 4.0)),
    "sdirk2": ((1.0 - math.sqrt(2.0) / 2.0, 0.0), (math.sqrt(2.0) / 2.0, 1.0 - math.sqrt(2.0) / 2.0)),
}


@functools.lru_cache(maxsize=64)
def _acceleration_jacobian(dyn) -> ca.Function:
    """``(z, u, p) -> d a / d z``: the Jacobian of the accelerations (the second half of the
    right-hand side) in the state, the part of a Newton matrix that is not identity."""
    from damper_casadi.emit.dynamics import SX_OPTIONS

    n = dyn.nx // 2
    z, u, p = ca.SX.sym("z", dyn.nx), ca.SX.sym("u", len(dyn.input_names)), ca.SX.sym("p", len(dyn.param_names))
    return ca.Function("jac_a", [z, u, p], [ca.jacobian(dyn.rhs(z, u, p)[n:], z)], SX_OPTIONS)


def _velocity_matrix(A, h, Jqs, Jvs):
    """The reduced Newton matrix of a two-stage method: block ``(i, k)`` is
    ``delta_ik I - h A_ik Jv_k - h^2 sum_j A_ij A_jk Jq_j``, with each stage's acceleration
    Jacobians ``Jq_k, Jv_k`` in the positions and the velocities."""
    eye = ca.SX.eye(Jqs[0].shape[0])
    return ca.vertcat(*[ca.horzcat(*[(eye if i == k else 0) - h * A[i][k] * Jvs[k]
                                     - h * h * sum(A[i][j] * A[j][k] * Jqs[j] for j in range(2))
                                     for k in range(2)]) for i in range(2)])


def check_integrator(method: str, newton: int = DEFAULT_NEWTON, where: str = "integrator") -> None:
    if method not in INTEGRATORS:
        raise DamperCasadiError(f"{where} = {method!r}; allowed: {', '.join(INTEGRATORS)}")
    if isinstance(newton, bool) or not isinstance(newton, int) or newton < 1:
        raise DamperCasadiError(f"newton_iterations = {newton!r} must be an integer of at least 1")


def check_jacobian(jacobian: str, where: str = "newton_jacobian") -> None:
    if jacobian not in NEWTON_JACOBIANS:
        raise DamperCasadiError(f"{where} = {jacobian!r}; allowed: {', '.join(NEWTON_JACOBIANS)}")


def step_function(dyn, method: str = "rk4", newton: int = DEFAULT_NEWTON, jacobian: str = "frozen") -> ca.Function:
    """The step of ``method`` for a model's :class:`~damper_casadi.emit.dynamics.Dynamics`;
    an implicit step's Newton iterations use the Jacobian at the step's start (``"frozen"``)
    or at every iterate (``"full"``)."""
    check_integrator(method, newton)
    check_jacobian(jacobian)
    if method == "rk4":
        return dyn.rk4_step
    return _implicit_graph(dyn, method, int(newton), jacobian)[0]


@functools.lru_cache(maxsize=64)
def _implicit_graph(dyn, method: str, newton: int, jacobian: str) -> "_LazyFunctions":
    """``(step, residual, both, stages)``: the implicit step ``(x, u, p, h) -> x_next``, the infinity
    norm of its stage equations' residual at the iterate it returns [state units], and the two
    as one function of the same expressions (``-> (x_next, residual)``: one Newton solve for both),
    and the stage increments the iterations return (``-> Z = [Z_1; Z_2]``, ``x_next = x + Z_2``)."""

    nx = dyn.nx
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", len(dyn.input_names))
    p = ca.SX.sym("p", len(dyn.param_names))
    h = ca.SX.sym("h")

    n = nx // 2

    def f(z):
        return dyn.rhs(z, u, p)

    jac = _acceleration_jacobian(dyn)

    def split(J):
        return J[:, :n], J[:, n:]

    # x = [q; v], f = [v; a(q, v)]: Newton systems reduced to the velocity increments
    f0 = f(x)
    Jq, Jv = split(ca.jacobian(f0[n:], x))
    eye = ca.SX.eye(n)
    full = jacobian == "full"
    if method == "radau2":
        A = TABLEAUX["radau2"]

        def residual(Z):
            F = [f(x + Z[0]), f(x + Z[1])]
            return [Z[i] - h * (A[i][0] * F[0] + A[i][1] * F[1]) for i in range(2)]

        A2 = tuple(tuple(sum(A[i][k] * A[k][j] for k in range(2)) for j in range(2)) for i in range(2))
        W = ca.vertcat(*[ca.horzcat(*[(eye if i == j else 0) - h * A[i][j] * Jv - h * h * A2[i][j] * Jq
                                      for j in range(2)]) for i in range(2)])
        Z = [h * (1.0 / 3.0) * f0, h * f0]  # stage increments, started on the explicit Euler line
        for _ in range(newton):
            r = residual(Z)
            rq, rv = [ri[:n] for ri in r], [ri[n:] for ri in r]
            if full:
                Jqs, Jvs = zip(*[split(jac(x + Z[j], u, p)) for j in range(2)])
                W = _velocity_matrix(A, h, Jqs, Jvs)
                rhs_v = ca.vertcat(*[-rv[i] - h * (A[i][0] * Jqs[0] @ rq[0] + A[i][1] * Jqs[1] @ rq[1])
                                     for i in range(2)])
            else:  # the simplified iteration, as it always was (the same graph, the same numbers)
                rhs_v = ca.vertcat(*[-rv[i] - h * Jq @ (A[i][0] * rq[0] + A[i][1] * rq[1]) for i in range(2)])
            dv = ca.solve(W, rhs_v)
            dv = [dv[:n], dv[n:]]
            dq = [h * (A[i][0] * dv[0] + A[i][1] * dv[1]) - rq[i] for i in range(2)]
            Z = [Z[i] + ca.vertcat(dq[i], dv[i]) for i in range(2)]
        x_next = x + Z[1]  # stiffly accurate: b equals the last row of A
        res = ca.mmax(ca.fabs(ca.vertcat(*residual(Z))))
        Zall = ca.vertcat(*Z)
    else:  # sdirk2
        g = 1.0 - math.sqrt(2.0) / 2.0

        def newton_stage(Z, explicit):
            W = eye - h * g * Jv - (h * g) ** 2 * Jq
            for _ in range(newton):
                jq = Jq
                if full:
                    jq, jv = split(jac(x + Z, u, p))
                    W = eye - h * g * jv - (h * g) ** 2 * jq
                r = Z - explicit - h * g * f(x + Z)
                rq, rv = r[:n], r[n:]
                dv = ca.solve(W, -rv - h * g * jq @ rq)
                Z = Z + ca.vertcat(h * g * dv - rq, dv)
            return Z, ca.mmax(ca.fabs(Z - explicit - h * g * f(x + Z)))

        Z1, r1 = newton_stage(h * g * f0, 0)
        F1 = f(x + Z1)
        Z2, r2 = newton_stage(h * F1, h * (1.0 - g) * F1)
        x_next = x + Z2
        res = ca.fmax(r1, r2)
        Zall = ca.vertcat(Z1, Z2)
    tag = "" if jacobian == "frozen" else "_full"
    return _LazyFunctions(f"{method}{tag}", [x, u, p, h], x_next, res, Zall)


class _LazyFunctions:
    """The four functions of one implicit step's expressions, each built when first asked for
    (``[0]`` step, ``[1]`` residual, ``[2]`` step and residual, ``[3]`` stages): building a
    CasADi Function from a full car's Newton graph takes about 0.3 s, and most callers need
    one or two of the four."""

    _NAMES = (("_step", ("x_next",)), ("_residual", ("residual",)), ("_step_residual", ("x_next", "residual")),
              ("_stages", ("Z",)))

    def __init__(self, name: str, inputs: list, x_next, res, stages):
        self._name, self._inputs = name, inputs
        self._outputs = {"x_next": x_next, "residual": res, "Z": stages}
        self._built: dict[int, ca.Function] = {}

    def __getitem__(self, i: int) -> ca.Function:
        from damper_casadi.emit.dynamics import SX_OPTIONS

        if i not in self._built:
            suffix, outs = self._NAMES[i]
            self._built[i] = ca.Function(self._name + suffix, self._inputs, [self._outputs[o] for o in outs],
                                         ["x", "u", "p", "h"], list(outs), SX_OPTIONS)
        return self._built[i]


def stage_residual_function(dyn, method: str, newton: int = DEFAULT_NEWTON, jacobian: str = "frozen") -> ca.Function:
    """``(x, u, p, h) -> residual``: the infinity norm [state units] of the implicit step's own
    stage equations at the iterate its Newton iterations return, from the step's start ``x``:
    how far the fixed iterations are from the exact implicit solution (machine precision when
    they converge; a knee crossed inside a step with a frozen Jacobian can leave 1e-3 and more)."""
    if method not in IMPLICIT:
        raise DamperCasadiError(f"stage_residual_function: {method!r} is not implicit; implicit: {', '.join(IMPLICIT)}")
    check_jacobian(jacobian)
    return _implicit_graph(dyn, method, int(newton), jacobian)[1]


def step_with_residual(dyn, method: str, newton: int = DEFAULT_NEWTON, jacobian: str = "frozen") -> ca.Function:
    """``(x, u, p, h) -> (x_next, residual)``: the implicit step and its stage residual
    (:func:`stage_residual_function`) from one Newton solve, for simulations that monitor it."""
    if method not in IMPLICIT:
        raise DamperCasadiError(f"step_with_residual: {method!r} is not implicit; implicit: {', '.join(IMPLICIT)}")
    check_jacobian(jacobian)
    return _implicit_graph(dyn, method, int(newton), jacobian)[2]




class ImplicitStep:
    """An implicit step as what it is: stage increments ``Z = [Z_1; Z_2]`` that solve the stage
    equations ``G(Z; x, u, p, h) = 0``, and ``x_next = x + Z_2``.

    Its derivatives follow from the implicit function theorem at the converged ``Z`` instead of
    from the Newton iterations that found it: ``dZ = -G_Z^{-1} (G_x dx + G_p dp)``, with one
    factorisation of ``G_Z`` per step shared by the tangent, the adjoint and the second-order
    sweeps (:class:`~damper_casadi.compiled.lap_sweep.CompiledSweep` builds them). The graph
    that is differentiated is one stage residual and one factorisation, not ``newton`` unrolled
    iterations, so the generated C is a fraction of the size and compiles in seconds.

    :meth:`initial` runs the step's ``newton`` iterations (``jacobian`` as in
    :func:`step_function`), :meth:`newton` one full Newton iteration (the Jacobians at the
    iterate): the compiled sweeps repeat it until the stage residual is near rounding (from the
    1e-7 the frozen iterations leave with a linear damper, one; where a sharp knee is crossed
    inside a step, up to five), where the implicit function theorem's derivatives are the
    step's exact ones.

    ``G_Z`` is ``[[I, -h A (x) I], [-h A (x) Jq, I - h A (x) Jv]]`` in the positions' and the
    velocities' increments, ``Jq, Jv`` the acceleration's Jacobians at each stage; it factors as
    ``L U`` with ``L = [[I, 0], [-h A (x) Jq, I]]`` and ``U = [[I, -h A (x) I], [0, W]]``, so one
    QR factorisation of the velocity system ``W`` (half the unknowns) solves it and its transpose.
    """

    def __init__(self, dyn, method: str, newton: int = DEFAULT_NEWTON, jacobian: str = "frozen"):
        if method not in IMPLICIT:
            raise DamperCasadiError(f"ImplicitStep: {method!r} is not implicit; implicit: {', '.join(IMPLICIT)}")
        check_integrator(method, newton)
        check_jacobian(jacobian)
        self.dyn, self.method, self.iterations, self.jacobian = dyn, method, int(newton), jacobian
        self.A = TABLEAUX[method]
        self.nx = dyn.nx
        self.n = dyn.nx // 2
        self.nz = 2 * dyn.nx
        self._stages = _implicit_graph(dyn, method, int(newton), jacobian)[3]

    def stages(self, Z):
        return Z[: self.nx], Z[self.nx:]

    def residual(self, x, u, p, h, Z):
        """The stage equations ``G = [Z_1 - h sum_k A_1k f(x + Z_k); Z_2 - ...]``."""
        A, Zs = self.A, self.stages(Z)
        F = [self.dyn.rhs(x + Zs[k], u, p) for k in range(2)]
        return ca.vertcat(*[Zs[i] - h * (A[i][0] * F[0] + A[i][1] * F[1]) for i in range(2)])

    def next_state(self, x, Z):
        return x + Z[self.nx:]

    def factor(self, x, u, p, h, Z) -> _StageFactor:
        """The factorisation of ``G_Z`` at ``Z`` (see the class)."""
        n, jac = self.n, _acceleration_jacobian(self.dyn)
        Js = [jac(x + Zk, u, p) for Zk in self.stages(Z)]
        Jq, Jv = [J[:, :n] for J in Js], [J[:, n:] for J in Js]
        return _StageFactor(n, self.A, h, Jq, _velocity_matrix(self.A, h, Jq, Jv), Jv)

    def initial(self, x, u, p, h):
        """``Z`` after the step's own ``newton`` iterations (:func:`step_function`'s stages)."""
        return self._stages(x, u, p, h)

    def newton(self, x, u, p, h, Z):
        """``Z`` after one full Newton iteration from ``Z``."""
        return Z - self.factor(x, u, p, h, Z).solve(self.residual(x, u, p, h, Z))

    def newton_chord(self, x, u, p, h, Z):
        """``Z`` after one full Newton iteration from ``Z`` and one more with the same
        factorisation (a chord step: a residual and a back-substitution, no Jacobians): from
        the 1e-7 a nearby start leaves after the full iteration, the chord step reaches the
        sweeps' 1e-12 where a second full iteration would cost as much as the first."""
        fac = self.factor(x, u, p, h, Z)
        for _ in range(1 + CHORD_STEPS):
            Z = Z - fac.solve(self.residual(x, u, p, h, Z))
        return Z


class _StageFactor:
    """``G_Z = L U`` at one ``Z`` (:class:`ImplicitStep`), ``W = Q R``: :meth:`solve` and
    :meth:`solve_t` apply ``G_Z^{-1}`` and ``G_Z^{-T}`` to stacked ``[Z_1; Z_2]``-shaped vectors."""

    def __init__(self, n, A, h, Jq, W, Jv):
        self.n, self.A, self.h, self.Jq, self.Jv = n, A, h, Jq, Jv
        # a diagonally implicit method's W is block lower triangular: a QR of each diagonal
        # block and block substitution (half the factorisation's work of the whole W)
        self.blocks = A[0][1] == 0.0
        if self.blocks:
            self.W21 = W[n:, :n]
            self.QR = [ca.qr(W[:n, :n]), ca.qr(W[n:, n:])]
        else:
            self.Q, self.R = ca.qr(W)

    def numbers(self):
        """The factorisation as one column (``Jq`` and ``Jv`` of each stage, then ``W``'s: its
        ``Q`` and its ``R``'s upper triangle, or each diagonal block's and ``W21``): a derivative
        function of another CasADi function can take it as an input (:meth:`of_numbers`)
        instead of factorising again."""
        parts = [ca.vec(self.Jq[0]), ca.vec(self.Jq[1]), ca.vec(self.Jv[0]), ca.vec(self.Jv[1])]
        pairs = self.QR if self.blocks else [(self.Q, self.R)]
        if self.blocks:
            parts.append(ca.vec(self.W21))
        for Q, R in pairs:
            m = R.size1()
            parts += [ca.vec(Q), ca.vertcat(*[R[i, j] for j in range(m) for i in range(j + 1)])]
        return ca.vertcat(*parts)

    @classmethod
    def of_numbers(cls, n, A, h, F) -> _StageFactor:
        """The factorisation :meth:`numbers` wrote into ``F`` (an SX column of its sparsity: its
        solves are then back-substitutions of ``R`` and products with ``Q``, in ``F``'s entries)."""
        self = cls.__new__(cls)
        self.n, self.A, self.h = n, A, h
        self.blocks = A[0][1] == 0.0
        at = [0]

        def take(rows, cols):
            k = at[0]
            at[0] += rows * cols
            return ca.reshape(F[k:k + rows * cols], rows, cols)

        def upper(m):
            R, k = ca.SX(m, m), at[0]
            at[0] += m * (m + 1) // 2
            for j in range(m):
                for i in range(j + 1):
                    R[i, j] = F[k]
                    k += 1
            return R

        self.Jq = [take(n, n), take(n, n)]
        self.Jv = [take(n, n), take(n, n)]
        if self.blocks:
            self.W21 = take(n, n)
            self.QR = [(take(n, n), upper(n)) for _ in range(2)]
        else:
            self.Q = take(2 * n, 2 * n)
            self.R = upper(2 * n)
        if at[0] != F.size1():
            raise ValueError(f"a stage factorisation of {n} positions has {at[0]} numbers, not {F.size1()}")
        return self

    def state_tangent(self, XD):
        """``G_x XD``: the stage equations' tangent along state seeds ``XD`` (nx x k), from the
        stages' acceleration Jacobians (``G_i = Z_i - h sum_k A_ik f(x + Z_k)`` with
        ``f = [v; a]``): no derivative of the model beyond those the factorisation took."""
        n, A, h = self.n, self.A, self.h
        q, v = XD[:n, :], XD[n:, :]
        FD = [ca.vertcat(v, self.Jq[k] @ q + self.Jv[k] @ v) for k in range(2)]
        return ca.vertcat(*[-h * (A[i][0] * FD[0] + A[i][1] * FD[1]) for i in range(2)])

    def _w_solve(self, b):
        if not self.blocks:
            return ca.solve(self.R, self.Q.T @ b)
        n, ((Q1, R1), (Q2, R2)) = self.n, self.QR
        y1 = ca.solve(R1, Q1.T @ b[:n, :])
        return ca.vertcat(y1, ca.solve(R2, Q2.T @ (b[n:, :] - self.W21 @ y1)))

    def _w_solve_t(self, b):
        if not self.blocks:
            return self.Q @ ca.solve(self.R.T, b)
        n, ((Q1, R1), (Q2, R2)) = self.n, self.QR
        y2 = Q2 @ ca.solve(R2.T, b[n:, :])
        return ca.vertcat(Q1 @ ca.solve(R1.T, b[:n, :] - self.W21.T @ y2), y2)

    def _split(self, r):
        n = self.n
        return [r[0:n, :], r[2 * n:3 * n, :]], [r[n:2 * n, :], r[3 * n:4 * n, :]]  # (q parts, v parts) per stage

    def solve(self, r):
        n, A, h, Jq = self.n, self.A, self.h, self.Jq
        rq, rv = self._split(r)
        b = ca.vertcat(*[rv[i] + h * (A[i][0] * (Jq[0] @ rq[0]) + A[i][1] * (Jq[1] @ rq[1])) for i in range(2)])
        dv = self._w_solve(b)
        dv = [dv[:n, :], dv[n:, :]]
        dq = [rq[i] + h * (A[i][0] * dv[0] + A[i][1] * dv[1]) for i in range(2)]
        return ca.vertcat(dq[0], dv[0], dq[1], dv[1])

    def solve_t(self, r):
        n, A, h, Jq = self.n, self.A, self.h, self.Jq
        rq, rv = self._split(r)
        b = ca.vertcat(*[rv[i] + h * (A[0][i] * rq[0] + A[1][i] * rq[1]) for i in range(2)])
        mv = self._w_solve_t(b)
        mv = [mv[:n, :], mv[n:, :]]
        mq = [rq[i] + h * Jq[i].T @ (A[0][i] * mv[0] + A[1][i] * mv[1]) for i in range(2)]
        return ca.vertcat(mq[0], mv[0], mq[1], mv[1])


@functools.lru_cache(maxsize=64)
def implicit_step(dyn, method: str, newton: int = DEFAULT_NEWTON, jacobian: str = "frozen") -> ImplicitStep:
    """One :class:`ImplicitStep` per model, method and iteration."""
    return ImplicitStep(dyn, method, int(newton), jacobian)
