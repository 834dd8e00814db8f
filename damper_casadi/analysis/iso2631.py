"""ISO 2631-1 frequency weightings: how a seated person feels whole-body vibration.

ISO 2631-1:1997 (Annex A) defines each weighting as the product of four analogue filters in
``p = j 2 pi f`` (angular frequencies ``w_i = 2 pi f_i``):

- band limiting, a second-order Butterworth high pass at ``f1`` and low pass at ``f2``::

      H_h = p^2 / (p^2 + sqrt(2) w1 p + w1^2),      H_l = w2^2 / (p^2 + sqrt(2) w2 p + w2^2)

- the acceleration-velocity transition (proportional to acceleration below ``f3``, to velocity
  above ``f4``)::

      H_t = (1 + p/w3) / (1 + p/(Q4 w4) + p^2/w4^2)

- the upward step (``Wk`` only), unity at high frequency::

      H_s = (p^2 + p w5/Q5 + w5^2) / (p^2 + p w6/Q6 + w6^2)

``Wk`` (vertical, seated: z) has f1 = 0.4, f2 = 100, f3 = f4 = 12.5, Q4 = 0.63, f5 = 2.37,
Q5 = 0.91, f6 = 3.35, Q6 = 0.91 Hz; ``Wd`` (horizontal: x, y) f1 = 0.4, f2 = 100, f3 = f4 = 2.0,
Q4 = 0.63 and no step. Their magnitudes at the third-octave frequencies are the standard's
Table 3 (tested to 1 %). The weighted acceleration's RMS ``a_w`` is the comfort measure (Annex
C: below 0.315 m/s^2 not uncomfortable, above 2 extremely); the vibration dose value
``VDV = (integral a_w^4 dt)^(1/4)`` [m/s^1.75] is the one for shocks.
"""

from __future__ import annotations

import math

import numpy as np

from damper_casadi.errors import AnalysisError

#: the weightings: their Annex A parameters [Hz] (f5/f6 None: no upward step)
WEIGHTINGS = {
    "wk": {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "Q4": 0.63, "f5": 2.37, "Q5": 0.91, "f6": 3.35,
           "Q6": 0.91, "what": "ISO 2631-1 Wk (vertical, seated)"},
    "wd": {"f1": 0.4, "f2": 100.0, "f3": 2.0, "f4": 2.0, "Q4": 0.63, "f5": None, "Q5": None, "f6": None,
           "Q6": None, "what": "ISO 2631-1 Wd (horizontal, seated)"},
}

#: what a weighting may be called: the two weightings and "none"
WEIGHTING_NAMES = ("wk", "wd", "none")


def check_weighting(name, where: str) -> str | None:
    """``name`` as a weighting key (``"wk"``, ``"wd"``), None for ``"none"``; anything else is
    refused naming ``where`` and what is allowed."""
    key = str(name).strip().lower() if isinstance(name, str) else name
    if key in ("none", None, ""):
        return None
    if key not in WEIGHTINGS:
        raise AnalysisError(f"{where}: unknown frequency weighting {name!r}; allowed: {', '.join(WEIGHTING_NAMES)} "
                            f"(ISO 2631-1: wk vertical, wd horizontal)")
    return key


def weighting_sections(name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The weighting's factors as second-order sections ``(numerator, denominator)`` in ``p``,
    highest power first: the low pass, the high pass, the transition, and (Wk) the step."""
    c = WEIGHTINGS[check_weighting(name, "weighting") or ""]
    w = {k: 2 * math.pi * c[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6") if c[k] is not None}
    r2 = math.sqrt(2.0)
    out = [(np.array([w["f2"] ** 2]), np.array([1.0, r2 * w["f2"], w["f2"] ** 2])),
           (np.array([1.0, 0.0, 0.0]), np.array([1.0, r2 * w["f1"], w["f1"] ** 2])),
           (np.array([w["f4"] ** 2 / w["f3"], w["f4"] ** 2]), np.array([1.0, w["f4"] / c["Q4"], w["f4"] ** 2]))]
    if c["f5"] is not None:
        out.append((np.array([1.0, w["f5"] / c["Q5"], w["f5"] ** 2]), np.array([1.0, w["f6"] / c["Q6"], w["f6"] ** 2])))
    return out


def weighting_polynomials(name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(numerator, denominator)`` of the weighting's transfer function in ``p``, highest power
    first (NumPy's ``polyval`` order)."""
    num, den = np.array([1.0]), np.array([1.0])
    for n, d in weighting_sections(name):
        num, den = np.polymul(num, n), np.polymul(den, d)
    return num, den


def weighting_factor(name: str, f) -> np.ndarray:
    """``|W(j 2 pi f)|``: the weighting's magnitude at ``f`` [Hz] (the standard's Table 3 factors)."""
    num, den = weighting_polynomials(name)
    p = 2j * math.pi * np.asarray(f, dtype=float)
    return np.abs(np.polyval(num, p) / np.polyval(den, p))


def weighting_state_space(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of the weighting filter, its second-order sections in series (each in
    controllable canonical form: well conditioned where one canonical form of the whole would
    not be); strictly proper (``D = 0``, the low pass first), so a Lyapunov analysis can append
    its states to a car's."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.array([[1.0]])
    for num, den in weighting_sections(name):
        a2, b2, c2, d2 = _tf2ss(num, den)
        n1 = A.shape[0]
        A = np.block([[A, np.zeros((n1, a2.shape[0]))], [b2 @ C, a2]])
        B = np.vstack([B, b2 @ D])
        C = np.hstack([d2 @ C, c2])
        D = d2 @ D
    return A, B, C, D


def _tf2ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A proper transfer function ``num/den`` (polynomial coefficients, highest power first) in
    controllable canonical form, as ``scipy.signal.tf2ss`` gives it (importing scipy.signal
    costs a fit about a second)."""
    den = np.asarray(den, dtype=float)
    num = np.asarray(num, dtype=float)
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = (num[1:] - num[0] * den[1:])[None, :]
    return A, B, C, np.array([[num[0]]])


def weighted_signal(name: str, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The weighted acceleration of a signal ``a`` [m/s^2] sampled at ``t`` [s] (evenly), from
    rest: the filter integrated exactly for a signal linear between its samples (the
    first-order hold of ``scipy.signal.lsim(..., interp=True)``, by one matrix exponential)."""
    import scipy.linalg

    A, B, C, D = weighting_state_space(name)
    t = np.asarray(t, dtype=float)
    u = np.asarray(a, dtype=float).ravel()
    if t.size < 2:
        return (D @ u[None, :]).ravel()
    dt = t[1] - t[0]
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=0.0):
        raise ValueError("weighted_signal: the samples are not evenly spaced")
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n], M[:n, n:n + 1], M[n, n + 1] = A * dt, B * dt, 1.0
    E = scipy.linalg.expm(M)
    Ad, B0, B1 = E[:n, :n], E[:n, n], E[:n, n + 1]
    X = np.zeros((u.size, n))
    x = np.zeros(n)
    for k in range(u.size - 1):  # x_{k+1} = Ad x_k + (B0 - B1) u_k + B1 u_{k+1}
        X[k] = x
        x = Ad @ x + (B0 - B1) * u[k] + B1 * u[k + 1]
    X[-1] = x
    return (X @ C.T).ravel() + D[0, 0] * u


def vdv(t: np.ndarray, a_w: np.ndarray) -> float:
    """The vibration dose value ``(integral a_w^4 dt)^(1/4)`` [m/s^1.75] of a weighted signal
    (the trapezoidal rule on its samples)."""
    t, a4 = np.asarray(t, dtype=float), np.asarray(a_w, dtype=float) ** 4
    if t.size < 2:
        return 0.0
    return float(np.trapezoid(a4, t) ** 0.25) if hasattr(np, "trapezoid") else float(np.trapz(a4, t) ** 0.25)


def ride_summary(trajectory, output: str = "body_acc", weighting: str = "wk") -> dict:
    """ISO 2631-1's measures of a trajectory's ``output`` (the body's vertical acceleration at
    the CG, m/s^2): its RMS, the weighted RMS ``a_w`` and the vibration dose value, with the
    weighting named; empty when the trajectory has no such output. JSON-ready.

    Where the trajectory carries the weighting filter integrated with the car (a fit whose
    objective weights the CG's acceleration: output ``a_w.<weighting>.cg``), ``a_w`` and the
    VDV are of that signal, the one the fit minimised (``"filter": "integrated"``); else the
    filter runs over the samples afterwards (``"sampled"``, exact for a signal linear between
    samples)."""
    if trajectory is None or output not in getattr(trajectory, "output_names", ()):
        return {}
    t = np.asarray(trajectory.t, dtype=float)
    a = np.asarray(trajectory.output(output), dtype=float)
    if t.size < 2 or not np.all(np.isfinite(a)):
        return {}
    own = f"a_w.{weighting}.cg"
    if output == "body_acc" and own in trajectory.output_names:
        aw, how = np.asarray(trajectory.output(own), dtype=float), "integrated"
    else:
        aw, how = weighted_signal(weighting, t, a), "sampled"
    return {"output": output, "weighting": weighting, "what": WEIGHTINGS[weighting]["what"],
            "rms": float(np.sqrt(np.mean(a**2))), "a_w": float(np.sqrt(np.mean(aw**2))), "vdv": vdv(t, aw),
            "duration_s": float(t[-1] - t[0]), "filter": how}
