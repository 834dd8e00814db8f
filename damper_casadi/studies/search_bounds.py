"""Topology search, the bound: what no passive strut can beat on the screen's linear car, road
and measure.

A ranking says which network is best, not how much is left. The **active** bound is the
H2-optimal active suspension of the same car: the conventional strut's damper replaced by a
force actuator at each strut (its spring kept), driven by full-state feedback of the car and the
road's shaping filter, ``u = -K x``, the gain minimising ``E[z^2] + rho E[u^2]`` (``z`` the
screen's measure; for a weighted comfort measure the weighting filter's output): one algebraic
Riccati equation (``scipy.linalg.solve_continuous_are``, with the measure's direct feedthrough of
the force as the cross term), then the closed loop's Lyapunov equation for ``E[z^2]`` and each
actuator's mean-square force. With full state information static feedback is optimal among all
causal controllers, and a passive strut is one of them, so at equal force a passive network's
measure is no better than the bound. ``rho`` is chosen so that the actuators' mean-square force
(summed over the struts) equals the conventional damper's at its screen optimum: the bound at
the conventional strut's force budget (by bisection in ``log rho``); it and the RMS forces are
reported.

The **semi-active** bound is the best skyhook-groundhook damper: at each strut the force
``-(c_sky v_body + c_ground v_wheel)`` (``v_body``, ``v_wheel`` the strut's ends' contributions to
its extension rate) where a damper can give it, else the nearest a damper can: the force
``-c v_rel`` with ``c`` held within the search's damping bounds (dissipative always; ``c_sky =
c_ground = c`` is the passive damper). The law is nonlinear, so it is measured by simulation:
the linear car and road filter discretised exactly over a step of :data:`SEMI_ACTIVE_DT` (the
road's white noise by Van Loan's integral), driven by one seeded realisation of
:data:`SEMI_ACTIVE_SECONDS`, the force held over each step; the loop is generated C (CasADi,
compiled where a compiler is found). The two gains are chosen by Nelder-Mead in their
logarithms from the conventional damper, and the bound is reported against the conventional
damper simulated on the same realisation (common random numbers: the comparison carries no
sampling error of its own; the value itself carries about 1 %).
"""

from __future__ import annotations

import math

import numpy as np

from damper_casadi.studies.search_file import SearchError, SearchSpec
from damper_casadi.studies.search_screen import Screen, candidate_model, lyapunov, screen_values


def actuator_matrix(model, C: np.ndarray, values: dict) -> tuple[np.ndarray, list[str], np.ndarray]:
    """``(B_u, dampers, J)``: the state derivative per unit force extending each damper's strut,
    ``[0; M^-1 J^T]`` with ``J`` the strut's extension rate per coordinate rate (the damper's
    velocity output's row of ``C``)."""
    from damper_casadi.symbolic import Damper

    dyn = model.dynamics
    n = dyn.nx // 2
    dampers = [e.name for e in model.topology.elements if isinstance(e, Damper)]
    if not dampers:
        raise SearchError(f"the active bound needs a strut to put an actuator at; model '{model.name}' has no damper")
    J = np.array([C[dyn.output_index(f"{d}.velocity"), n:] for d in dampers])
    M = np.array(dyn.mass_matrix(np.zeros(n), dyn.parameter_vector(values)), dtype=float)
    return np.vstack([np.zeros((n, len(dampers))), np.linalg.solve(M, J.T)]), dampers, J


def lqr_h2(A, Bu, G, W: float, Cz, Dz, rho: float, exo=()) -> dict:
    """The H2-optimal state feedback of ``x' = A x + Bu u + G w`` (``w`` white of intensity
    ``W``) for ``z = Cz x + Dz u``: ``K`` minimising ``E[z'z] + rho E[u'u]``, and at it
    ``E[z'z]``, each force's mean square and the closed loop's covariance.

    ``exo``: the states no force reaches and nothing feeds (the road's shaping filter, slow
    and stable): the Riccati equation is solved for the others alone and the feedforward of
    the exogenous ones from a Sylvester equation (their Hamiltonian eigenvalues, near the
    imaginary axis at the filter's slow pole, would defeat a Riccati solver of the whole)."""
    import scipy.linalg

    N = A.shape[0]
    r = np.asarray(sorted(exo), dtype=int)
    c = np.setdiff1d(np.arange(N), r)
    m = Bu.shape[1]
    R = Dz.T @ Dz + rho * np.eye(m)
    Q, S = Cz.T @ Cz, Cz.T @ Dz
    Ac, Bc, Qc, Sc = A[np.ix_(c, c)], Bu[c], Q[np.ix_(c, c)], S[c]
    # a mode the measure does not see and the force does not damp would put the Hamiltonian's
    # eigenvalues on the axis: a weight 1e-12 of the largest on every state keeps it off
    Qc = Qc + 1e-12 * max(float(np.max(np.abs(np.diag(Qc)))), 1e-300) * np.eye(c.size)
    Pcc = scipy.linalg.solve_continuous_are(Ac, Bc, Qc, R, s=Sc)
    Kc = np.linalg.solve(R, Bc.T @ Pcc + Sc.T)
    K = np.zeros((m, N))
    K[:, c] = Kc
    if r.size:
        Acr, Ar, Qcr, Sr = A[np.ix_(c, r)], A[np.ix_(r, r)], Q[np.ix_(c, r)], S[r]
        rhs = -(Pcc @ Acr + Qcr - (Pcc @ Bc + Sc) @ np.linalg.solve(R, Sr.T))
        Pcr = scipy.linalg.solve_sylvester((Ac - Bc @ Kc).T, Ar, rhs)
        K[:, r] = np.linalg.solve(R, Bc.T @ Pcr + Sr.T)
    return {"K": K, **closed_loop(A, Bu, G, W, Cz, Dz, K)}


def closed_loop(A, Bu, G, W: float, Cz, Dz, K) -> dict:
    """``E[z'z]``, each force's mean square and the covariance under ``u = -K x``."""
    Acl, Cl = A - Bu @ K, Cz - Dz @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return {"J": math.inf, "force_ms": np.full(K.shape[0], math.inf), "P": None}
    Pc, _ = lyapunov(Acl, -W * (G @ G.T), "schur")
    return {"J": float(np.trace(Cl @ Pc @ Cl.T)), "force_ms": np.diag(K @ Pc @ K.T).copy(), "P": Pc}


def _with_weighting(sc: Screen, A, Bu, G, Ca, Da):
    """The weighting filter's states appended (after the road's): ``(A, Bu, G, Cz, Dz)`` of
    its output."""
    if sc.weighting is None:
        return A, Bu, G, Ca, Da
    big, Gb, cw = sc.with_filter(A, G, Ca)
    return big, np.vstack([Bu, sc.filter[1] @ Da]), Gb, cw, np.zeros((1, Bu.shape[1]))


def _conventional_system(spec: SearchSpec, conv_row: dict) -> dict:
    """The conventional candidate's car, its damper's force budget at the screen optimum, and
    the car without its dampers with a force at each strut (and the weighting filter where the
    measure has one): what both bounds are computed on."""
    if not math.isfinite(conv_row["value"]):
        raise SearchError("the bounds need the conventional strut's screen optimum (it failed)")
    cand = next(c for c in spec.candidates() if c.conventional)
    linear, values = screen_values(spec)
    model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
    sc = Screen(model, spec.measure, spec.road_class, spec.speed, [], weighting=spec.weighting)
    at = {**model.values, **conv_row["params"]}
    # the conventional damper's force budget at its optimum
    A, B, C, D = sc.matrices(conv_row["params"])
    Aa, G, Ca, T, Ti = sc.augmented(A, B, C, D)
    P, _ = lyapunov(Aa, -sc.W * (G @ G.T), "schur")
    Bu_car, dampers, J = actuator_matrix(model, C, at)
    nr = Aa.shape[0] - A.shape[0]
    rows_f = np.array([C[model.dynamics.output_index(f"{d}.force")] for d in dampers])
    Cf = np.hstack([rows_f, np.zeros((len(dampers), nr))]) @ Ti
    budget = float(np.sum(np.diag(Cf @ P @ Cf.T)))
    # the car without its dampers, an actuator at each strut
    zero = {k: 0.0 for k in conv_row["params"] if model.kind(k) == "damping"}
    A0, B0, C0, D0 = sc.matrices({**conv_row["params"], **zero})
    Aa0, G0, Ca0, T0, Ti0 = sc.augmented(A0, B0, C0, D0)
    Bu = T0 @ np.vstack([Bu_car, np.zeros((nr, len(dampers)))])
    Da = np.array([Bu_car[i] if src == "acc" else np.zeros(len(dampers)) for src, i in sc.rows]) \
        / math.sqrt(len(sc.rows))
    return {"sc": sc, "model": model, "Bu_car": Bu_car, "dampers": dampers, "budget": budget, "J": J, "Ti": Ti0,
            "road": range(A.shape[0], A.shape[0] + nr), "weighted": _with_weighting(sc, Aa0, Bu, G0, Ca0, Da)}


def active_bound_of(spec: SearchSpec, conv_row: dict, progress=None) -> dict:
    """The active bound (see the module docstring) of the conventional strut's screen row
    ``conv_row``: its value, gain over the conventional strut, the weight ``rho`` and each
    actuator's RMS force (:func:`passive_share` adds the best passive network's share)."""
    import scipy.optimize

    say = progress or (lambda s: None)
    sys_ = _conventional_system(spec, conv_row)
    sc, dampers, budget, road = sys_["sc"], sys_["dampers"], sys_["budget"], sys_["road"]
    Ab, Bb, Gb, Cz, Dz = sys_["weighted"]
    def excess(log_rho: float) -> float:
        """log of the actuators' mean-square force over the budget at ``rho = 10^log_rho``;
        +inf where the weight is too small for the Riccati solver, -inf too large (the
        closed loop then nearly the undamped car, its Hamiltonian's eigenvalues on the axis)."""
        import numpy.linalg

        try:
            out = lqr_h2(Ab, Bb, Gb, sc.W, Cz, Dz, 10.0 ** log_rho, road)
        except numpy.linalg.LinAlgError:
            return -math.inf if log_rho > scale else math.inf
        f = float(np.sum(out["force_ms"]))
        return math.log(f) - math.log(budget) if f > 0 and math.isfinite(f) else math.inf

    # the weight's natural scale: the conventional's measure per unit of its force, squared
    scale = math.log10(conv_row["value"] ** 2 / budget)
    lo, hi = scale - 2.0, scale + 2.0  # the force falls as rho grows: bracket the budget
    while not excess(lo) >= 0 and lo > scale - 12:
        lo -= 2.0
    while not excess(hi) <= 0 and hi < scale + 12:
        hi += 2.0
    e_lo, e_hi = excess(lo), excess(hi)
    if not (e_lo >= 0 >= e_hi and math.isfinite(e_lo) and math.isfinite(e_hi)):
        raise SearchError(f"the active bound: no weight rho in 1e{lo:.3g}..1e{hi:.3g} gives the conventional "
                          f"damper's force budget ({math.sqrt(budget):.4g} N RMS)")
    log_rho = scipy.optimize.brentq(excess, lo, hi, xtol=1e-10)
    out = lqr_h2(Ab, Bb, Gb, sc.W, Cz, Dz, 10.0 ** log_rho, road)
    value = math.sqrt(out["J"])
    gain = 100 * (1 - value / conv_row["value"])
    say(f"bound active (H2 full-state feedback at the conventional damper's RMS force {math.sqrt(budget):.4g} N): "
        f"{value:.6g} ({gain:+.2f} % over the conventional)")
    return {"value": value, "gain_pct": gain, "rho": 10.0 ** log_rho, "rho_unit": "1" if _unit(spec) == "N" else f"({_unit(spec)})^2/N^2",
            "force_rms_N": {d: float(math.sqrt(f)) for d, f in zip(dampers, out["force_ms"])},
            "force_budget_rms_N": math.sqrt(budget),
            "what": "H2-optimal active suspension: a force at each strut by full-state feedback (car and road "
                    "filter), its mean-square force the conventional damper's at its screen optimum"}


def active_bound(spec: SearchSpec, screen_rows: list[dict], progress=None) -> dict:
    """The active bound (see the module docstring) beside the screen's rows: its value, gain
    over the conventional strut, the weight ``rho``, each actuator's RMS force and what share
    of the active gain the best passive network reaches."""
    conv_row = next(r for r in screen_rows if r["conventional"])
    return passive_share(active_bound_of(spec, conv_row, progress), screen_rows)


def passive_share(bound: dict, screen_rows: list[dict]) -> dict:
    """``bound`` (:func:`active_bound_of`'s) with the best passive network of ``screen_rows``
    (ranked, with their gains) and the share of the active gain it reaches."""
    best = min((r for r in screen_rows if math.isfinite(r["value"])), key=lambda r: r["value"])
    gain = bound["gain_pct"]
    return {**bound, "best_passive": best["network"],
            "best_passive_share_pct": 100 * best["gain_pct"] / gain if gain > 0 else float("nan")}


def active_spectrum(spec: SearchSpec, screen_rows: list[dict], rho: float) -> np.ndarray:
    """The measure's one-sided power spectral density [unit^2/Hz] under the active bound's
    feedback at weight ``rho``, at :data:`~damper_casadi.studies.search_screen.BAND_FREQUENCIES`
    (the closed loop of car and road filter driven by the road's white noise)."""
    from damper_casadi.studies.search_screen import BAND_FREQUENCIES, psd

    conv_row = next(r for r in screen_rows if r["conventional"])
    sys_ = _conventional_system(spec, conv_row)
    Ab, Bb, Gb, Cz, Dz = sys_["weighted"]
    K = lqr_h2(Ab, Bb, Gb, sys_["sc"].W, Cz, Dz, rho, sys_["road"])["K"]
    return psd(Ab - Bb @ K, Gb, Cz - Dz @ K, sys_["sc"].W, BAND_FREQUENCIES)


#: the semi-active simulation's step [s] and length [s], and its random road's seed
SEMI_ACTIVE_DT = 2e-3
SEMI_ACTIVE_SECONDS = 120.0
SEMI_ACTIVE_SEED = 2631


def discretised(A, G, W: float, dt: float):
    """``(Phi, L)``: ``x_{k+1} = Phi x_k + L e_k`` with ``e_k`` standard normal is ``x' = A x + G w``
    (``w`` white of intensity ``W``) sampled exactly every ``dt`` (Van Loan's integral for the
    noise's covariance, ``L`` its Cholesky factor)."""
    import scipy.linalg

    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, W * (G @ G.T), A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    Q = (Q + Q.T) / 2
    w, V = np.linalg.eigh(Q)
    return Phi, V * np.sqrt(np.clip(w, 0.0, None))


def semi_active_loop(Phi, Gam, Cz, Dz, Jb, Jw, c_lo: float, c_hi: float, steps: int):
    """The simulation as one CasADi function ``(x0, E, gains) -> (sum z^2, sum u^2 per strut)``
    over ``steps`` steps (``E``: each step's standard normal draws), generated as C where it can
    be; ``gains = [c_sky, c_ground]``."""
    import casadi as ca

    from damper_casadi.compiled.build import maybe_compiled

    n = Phi.shape[0]
    x, e, g = ca.SX.sym("x", n), ca.SX.sym("e", n), ca.SX.sym("g", 2)
    vb, vw = ca.mtimes(ca.DM(Jb), x), ca.mtimes(ca.DM(Jw), x)
    vrel = vb + vw
    want = -(g[0] * vb + g[1] * vw)
    # the damping a damper would need, held within [c_lo, c_hi]; at rest no force
    small = 1e-9
    cd = ca.if_else(ca.fabs(vrel) > small, -want / ca.if_else(ca.fabs(vrel) > small, vrel, 1.0), c_lo)
    u = -ca.fmin(ca.fmax(cd, c_lo), c_hi) * vrel
    z = ca.mtimes(ca.DM(Cz), x) + ca.mtimes(ca.DM(Dz), u)
    step = ca.Function("semi_active_step", [x, e, g], [ca.mtimes(ca.DM(Phi), x) + ca.mtimes(ca.DM(Gam), u) + e,
                                                       ca.sumsqr(z), u * u])
    acc = step.mapaccum("semi_active", steps)
    x0, E, gg = ca.MX.sym("x0", n), ca.MX.sym("E", n, steps), ca.MX.sym("g", 2)
    _, Z, U = acc(x0, E, gg)
    fn = ca.Function("semi_active_sum", [x0, E, gg], [ca.sum2(Z), ca.sum2(U)])
    fast, _ = maybe_compiled(fn, required=False, derivatives=0)
    return fast


def semi_active_simulation(spec: SearchSpec, conv_row: dict, seconds: float = SEMI_ACTIVE_SECONDS) -> dict:
    """The semi-active bound's simulation: the exactly discretised car (``Phi``, ``Gam`` for the
    held force, ``L`` for the road's noise), the measure (``Cz``, ``Dz``), the struts' ends'
    parts of their extension rates (``Jb`` body, ``Jw`` wheel), the seeded draws ``E`` and the
    compiled ``loop``."""
    import scipy.linalg

    sys_ = _conventional_system(spec, conv_row)
    sc, model, dampers = sys_["sc"], sys_["model"], sys_["dampers"]
    Ab, Bb, Gb, Cz, Dz = sys_["weighted"]
    n, nx = model.dynamics.nx // 2, model.dynamics.nx
    roles = [c.role for c in model.topology.coordinates]
    body = np.array([r in ("heave", "roll", "pitch") for r in roles])
    J, Ti = sys_["J"], sys_["Ti"]  # each strut's extension rate per coordinate rate; the similarity's inverse
    N0 = Ti.shape[0]
    Jb = np.zeros((len(dampers), Ab.shape[0]))
    Jw = np.zeros((len(dampers), Ab.shape[0]))
    Jb[:, n:nx], Jw[:, n:nx] = J * body, J * ~body
    Jb[:, :N0], Jw[:, :N0] = Jb[:, :N0] @ Ti, Jw[:, :N0] @ Ti  # on the (transformed) state
    dt, steps = SEMI_ACTIVE_DT, int(round(seconds / SEMI_ACTIVE_DT))
    Phi, L = discretised(Ab, Gb, sc.W, dt)
    N, m = Ab.shape[0], Bb.shape[1]
    Mx = np.zeros((N + m, N + m))  # the force held over the step: its response by the augmented exponential
    Mx[:N, :N], Mx[:N, N:] = Ab, Bb
    Gam = scipy.linalg.expm(Mx * dt)[:N, N:]
    E = L @ np.random.default_rng(SEMI_ACTIVE_SEED).standard_normal((N, steps))
    c_lo, c_hi = spec.bounds["damping"]
    return {"loop": semi_active_loop(Phi, Gam, Cz, Dz, Jb, Jw, c_lo, c_hi, steps), "x0": np.zeros(N), "E": E,
            "steps": steps, "dt": dt, "Phi": Phi, "Gam": Gam, "L": L, "Cz": Cz, "Dz": Dz, "Jb": Jb, "Jw": Jw,
            "c_lo": c_lo, "c_hi": c_hi, "dampers": dampers, "model": model}


def semi_active_bound(spec: SearchSpec, screen_rows: list[dict], progress=None,
                      seconds: float = SEMI_ACTIVE_SECONDS) -> dict:
    """The semi-active bound (see the module docstring) beside the screen's rows, simulated
    over ``seconds`` of random road."""
    import scipy.optimize

    say = progress or (lambda s: None)
    conv_row = next(r for r in screen_rows if r["conventional"])
    sim = semi_active_simulation(spec, conv_row, seconds)
    loop, x0, E, steps, dampers, model = sim["loop"], sim["x0"], sim["E"], sim["steps"], sim["dampers"], sim["model"]
    c_lo, c_hi, dt = sim["c_lo"], sim["c_hi"], sim["dt"]

    import time

    said = {"t": time.monotonic(), "n": 0, "best": math.inf}

    def measure(gains) -> tuple[float, np.ndarray]:
        z2, u2 = loop(x0, E, np.asarray(gains, dtype=float))
        v = math.sqrt(float(z2) / steps)
        said["n"] += 1
        said["best"] = min(said["best"], v)
        if time.monotonic() - said["t"] >= 8.0:  # a line at least every 10 s
            say(f"bound semi-active: {said['n']} simulations, the best so far {said['best']:.6g}")
            said["t"] = time.monotonic()
        return v, np.sqrt(np.asarray(u2, dtype=float).ravel() / steps)

    c = float(np.mean([conv_row["params"][k] for k in conv_row["params"] if model.kind(k) == "damping"]))
    passive, _ = measure([c, c])
    say(f"bound semi-active: the conventional damper simulated on the same road, {passive:.6g}")
    res = scipy.optimize.minimize(lambda lg: measure(np.exp(lg))[0], np.log([c, c]), method="Nelder-Mead",
                                  options={"xatol": 1e-3, "fatol": 1e-5 * passive, "maxfev": 80})
    gains = np.exp(res.x)
    value, force = measure(gains)
    gain = 100 * (1 - value / passive)
    say(f"bound semi-active (skyhook {gains[0]:.4g}, groundhook {gains[1]:.4g} N*s/m): {value:.6g} ({gain:+.2f} % "
        f"over the conventional on the same road)")
    return {"value": value, "gain_pct": gain, "c_sky": float(gains[0]), "c_ground": float(gains[1]),
            "conventional_simulated": passive, "force_rms_N": {d: float(f) for d, f in zip(dampers, force)},
            "damping_bounds": [float(c_lo), float(c_hi)], "seconds": float(seconds), "dt_s": dt,
            "seed": SEMI_ACTIVE_SEED, "evaluations": int(res.nfev),
            "what": "skyhook-groundhook semi-active damper at each strut (dissipative, damping within the "
                    "search's bounds), by simulation on one seeded random road against the conventional damper "
                    "on the same road"}


def _unit(spec: SearchSpec) -> str:
    from damper_casadi.studies.search_file import MEASURES

    return MEASURES[spec.measure][1]
