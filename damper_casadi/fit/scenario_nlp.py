"""The NLP of a multi-scenario fit: every scenario's transcription over one shared parameter vector.

Each scenario keeps its own transcription (its compiled lap sweep, its shooting states, its
constraints); the joint NLP stacks them: ``x = [z; X_1; ...; X_n (; t)]`` with ``z`` the scaled
shared parameters, and minimises the aggregate of :mod:`damper_casadi.fit.scenarios`.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from damper_casadi.errors import DamperCasadiError


def _stack(sp, trs, starts, z, refs):
    """Each scenario's relative regret ``s (v - v*)/|v*|`` (its reported value against its own
    optimum ``v*``, zero there, positive where the joint setup is worse for it) and its
    constraints, as expressions of ``z`` and its own shooting states: ``(r, X syms, g, lbg,
    ubg, X0)``. The NLP's objective of a scenario is ``J = s v/|v0|`` (``(v/v0)^2`` for a
    least-squares term), so ``s v/|v*| = u |v0|/|v*|`` with ``u = J`` (``sqrt(J)``)."""
    nz = z.numel()
    r, Xs, g, lbg, ubg, X0 = [], [], [], [], [], []
    for i, (tr, st, ref) in enumerate(zip(trs, starts, refs)):
        nX = tr.nlp["x"].numel() - nz
        X = ca.MX.sym(f"X{i}", nX)
        fg = ca.Function(f"fg{i}", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"], tr.nlp["g"]])
        pv = tr.parameters(st.x0, st.J0, st.scales)
        f_i, g_i = fg(ca.vertcat(z, X), pv)
        bo = tr.bound
        v0 = float(bo.reported(st.v0, st.scales))
        s_ = bo.sense
        q = abs(v0) / max(abs(ref), 1e-300)
        u = ca.sqrt(f_i) if len(bo.terms) == 1 and bo.terms[0].least_squares else f_i
        r.append(u * q - s_ * ref / max(abs(ref), 1e-300))
        Xs.append(X)
        g.append(g_i)
        lbg.append(tr.lbg)
        ubg.append(tr.ubg)
        X0.append(np.asarray(st.w0[nz:], dtype=float))
    return r, Xs, g, lbg, ubg, X0


def _nlp(sp, trs, starts, refs):
    """The joint NLP, its start and bounds."""
    nz = len(sp.free)
    z = ca.MX.sym("z", nz)
    r, Xs, g, lbg, ubg, X0 = _stack(sp, trs, starts, z, refs)
    w = np.array([wt for _, wt, _ in sp.scenarios], dtype=float)
    lbz, ubz, z0 = trs[0].lbz, trs[0].ubz, starts[0].w0[:nz]
    x = [z, *Xs]
    x0 = [z0, *X0]
    lbx = [lbz, *(-np.inf * np.ones(a.size) for a in X0)]
    ubx = [ubz, *(np.inf * np.ones(a.size) for a in X0)]
    if sp.aggregate == "worst":
        t = ca.MX.sym("t")
        x.append(t)
        r0 = ca.Function("r0", [z, *Xs], [ca.vertcat(*r)])(starts[0].w0[:nz], *X0)
        x0.append(np.full(1, float(np.max(np.asarray(r0)))))  # the start's worst regret: a feasible t
        lbx.append(-np.inf * np.ones(1))
        ubx.append(np.inf * np.ones(1))
        f = t
        g += [ri - t for ri in r]
        lbg += [-np.inf * np.ones(1)] * len(r)
        ubg += [np.zeros(1)] * len(r)
    else:
        f = sum(wi * ri for wi, ri in zip(w, r)) / w.sum()
    nlp = {"x": ca.vertcat(*x), "f": f, "g": ca.vertcat(*g) if g else ca.MX(0, 1)}
    cat = lambda parts: np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts] or [np.zeros(0)])  # noqa: E731
    return nlp, cat(x0), cat(lbx), cat(ubx), cat(lbg), cat(ubg)


def _solve(sp, probs, refs, hessian: str, z_start, progress):
    """One Ipopt solve of the joint NLP with ``hessian``, from ``z_start`` [SI] (None: the
    problems' start): Ipopt's status, iterations and the shared parameters."""
    from damper_casadi import interrupt
    from damper_casadi.fit.transcription import LBFGS_HISTORY, _IterationReporter

    if z_start is not None:
        probs = [dataclasses.replace(p, free=tuple(dataclasses.replace(f, initial=z_start[f.name]) for f in p.free))
                 for p in probs]
    trs = [dataclasses.replace(p, hessian=hessian).transcribe() for p in probs]
    if not all(np.allclose(tr.scale, trs[0].scale) for tr in trs):
        raise DamperCasadiError(f"scenarios '{sp.name}': the scenarios start their free parameters differently")
    starts = [tr._start() for tr in trs]
    nlp, x0, lbx, ubx, lbg, ubg = _nlp(sp, trs, starts, refs)
    p0 = probs[0]
    opts = {"ipopt": {"print_level": 0, "max_iter": p0.max_iter, "tol": p0.tol, "hessian_approximation": hessian,
                      **({"limited_memory_max_history": LBFGS_HISTORY} if hessian == "limited-memory" else {}),
                      "honor_original_bounds": "yes", "sb": "yes"}, "print_time": False}
    if progress is not None:
        opts["iteration_callback"] = _IterationReporter("progress", nlp["x"].numel(), nlp["g"].numel(), 0,
                                                        lambda m: progress("  " + m), [])
    solver = ca.nlpsol("scenarios", "ipopt", nlp, opts)
    try:
        res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    except KeyboardInterrupt:
        interrupt.request()
        res = None
    interrupt.check(f"the solve of scenarios '{sp.name}'")
    stats = solver.stats()
    zopt = np.asarray(res["x"]).ravel()[: len(sp.free)] * trs[0].scale
    return {"status": str(stats.get("return_status")), "success": stats.get("return_status") == "Solve_Succeeded",
            "iterations": int(stats.get("iter_count", 0)),
            "params": {f.name: float(v) for f, v in zip(sp.free, zopt)}}


def solve_joint(sp, probs, refs, progress=None) -> dict:
    """The joint optimum against the scenarios' own optima ``refs`` (their reported values):
    L-BFGS (or the exact Hessian where a scenario's problem asks for it), polished with the
    exact Hessian from its last iterate where L-BFGS stops short of success (as a single fit
    is, :attr:`FitProblem.polish`)."""
    from damper_casadi.fit.problem import POLISH_STATUSES

    hessian = "exact" if any(p.hessian == "exact" for p in probs) else "limited-memory"
    first = _solve(sp, probs, refs, hessian, None, progress)
    if first["success"] or hessian == "exact" or first["status"] not in POLISH_STATUSES or \
            not all(p.polish for p in probs):
        return first
    if progress is not None:
        progress(f"L-BFGS stopped at {first['status']}: polishing with the exact Hessian from its last iterate")
    second = _solve(sp, probs, refs, "exact", first["params"], progress)
    second["iterations"] += first["iterations"]
    second["polish"] = {"first_status": first["status"], "first_iterations": first["iterations"]}
    return second
