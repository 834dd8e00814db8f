"""A damper law fitted to each setting's dyno points by least squares.

Any bundled law (``linear``, ``knee``, ``asymmetric_knee``, ``multi_knee``, ``spline``: the
model options' names) is fitted to one setting's points with SciPy's bounded trust-region
least squares on the law's exact Jacobian (SymPy), from several starts where the law has a
knee (its knee velocity is the one parameter a bad start misplaces). The result of a setting
is its parameters [SI], the residual RMS [N] and the worst point.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass

import numpy as np

from damper_casadi.errors import DamperCasadiError, InputDataError

#: the knee velocities [m/s] a knee law's fit starts from (the best fit is kept)
KNEE_STARTS = (0.02, 0.05, 0.1, 0.2)
#: the unit of each parameter kind
KIND_UNITS = {"damping": "N*s/m", "velocity": "m/s", "force": "N"}


class LawFitError(DamperCasadiError):
    """A law's least squares did not converge on a setting's points."""


def law_names() -> tuple[str, ...]:
    """The laws a dyno fit takes (the models' ``damper`` option values)."""
    return tuple(_common().DAMPER_LAWS)


def _common():
    return importlib.import_module("damper_casadi.models._common")


@functools.lru_cache(maxsize=None)
def law_functions(law: str):
    """``(names, kinds, force(v, p), jacobian(v, p))`` of a law, numeric (NumPy).

    Raises
    ------
    InputDataError
        When ``law`` is not one of :func:`law_names`.
    """
    import sympy as sp

    if law not in law_names():
        raise InputDataError(f"damper law {law!r}: allowed are {', '.join(law_names())}")
    obj = _common().damper_law(law)
    syms = list(obj.parameters)
    names = tuple(s.name for s in syms)
    kinds = tuple(obj.parameter_kinds)
    v = sp.Dummy("v")
    expr = obj.force(v)
    f = sp.lambdify([v, syms], expr, "numpy")
    jac = sp.lambdify([v, syms], [sp.diff(expr, s) for s in syms], "numpy")
    return names, kinds, f, jac


@dataclass(frozen=True)
class LawFit:
    """One setting's fitted law.

    Parameters
    ----------
    law : str
    values : dict
        Parameter name -> value [SI].
    rms_N : float
        Residual RMS [N].
    worst : dict
        The point furthest from the curve: ``velocity_m_s``, ``force_N``, ``residual_N``, ``line``.
    points : int
    """

    law: str
    values: dict
    rms_N: float
    worst: dict
    points: int

    def force(self, v) -> np.ndarray:
        """The fitted curve [N] at extension velocities ``v`` [m/s]."""
        names, _, f, _ = law_functions(self.law)
        v = np.asarray(v, dtype=float)
        return np.asarray(f(v, [self.values[n] for n in names]), dtype=float) * np.ones_like(v)


def _roles(law: str) -> list[tuple[str, object]]:
    """Each parameter's part in the law, read from the law object (never from a name): a
    damping ``("low", None)``/``("high", None)``/``("slope", None)``, a knee ``("knee", i)``
    (its order), a spline force ``("force", (side, velocity))``."""
    obj = _common().damper_law(law)
    params = list(obj.parameters)
    high = {b for _, b in (getattr(obj, "high_speed_pairs", None) or ())}
    low = {a for a, _ in (getattr(obj, "high_speed_pairs", None) or ())}
    knees = [p for p, k in zip(params, obj.parameter_kinds) if k == "velocity"]
    sides = {}
    for side in ("rebound", "bump"):
        for i, f in enumerate(getattr(obj, side, ()) or ()):
            sides[f] = (side, obj.velocities[i])
    out = []
    for p, kind in zip(params, obj.parameter_kinds):
        if kind == "velocity":
            out.append(("knee", knees.index(p) if isinstance(obj, _multi_knee()) else 0))
        elif kind == "force":
            out.append(("force", sides[p]))
        else:
            out.append(("high" if p in high and p not in low else "low" if p in low else "slope", None))
    return out


def _multi_knee():
    from damper_casadi.symbolic.elements import MultiKneeLaw

    return MultiKneeLaw


def _starts(law: str, names, kinds, v, F) -> list[np.ndarray]:
    """Starting points from the data: secant slopes for damping, the data's forces at a
    spline's velocities, and :data:`KNEE_STARTS` for knee velocities (a multi-knee law's
    later knees three times apart)."""
    a = np.abs(v)
    med = float(np.median(a))

    def secant(mask):
        return float(np.sum(F[mask] * v[mask]) / max(np.sum(v[mask] ** 2), 1e-300)) if mask.any() else None

    slope = secant(np.ones_like(v, dtype=bool))
    c_low = secant(a <= med) or slope
    c_high = secant(a > med) or slope
    c_low, c_high, slope = (max(c, 1.0) for c in (c_low, c_high, slope))
    knees = [k for k in KNEE_STARTS if k < a.max()] or [a.max() / 2]
    roles = _roles(law)
    out = []
    for k in knees:
        x = []
        for role, arg in roles:
            if role == "knee":
                x.append(k * 3 ** arg)
            elif role == "force":
                side, vel = arg
                mask = v > 0 if side == "rebound" else v < 0
                sv, sf = (a[mask], np.abs(F[mask])) if mask.any() else (a, np.abs(F))
                o = np.argsort(sv)
                x.append(max(float(np.interp(vel, sv[o], sf[o])), 1.0))
            else:
                x.append({"low": c_low * 1.5, "high": c_high, "slope": slope}[role])
        out.append(np.asarray(x))
        if not any(r == "knee" for r, _ in roles):
            break
    return out


def fit_law(law: str, velocity, force, lines=None, where: str = "dyno data") -> LawFit:
    """Fit ``law`` to points ``(velocity [m/s], force [N])``, extension positive.

    Parameters
    ----------
    law : str
        One of :func:`law_names`.
    velocity, force : array_like
    lines : sequence of int, optional
        The file line of each point (reported with the worst one).
    where : str
        What the points are, for messages.

    Returns
    -------
    LawFit

    Raises
    ------
    InputDataError
        Fewer points than the law has parameters, or none on a side an asymmetric law needs.
    LawFitError
        When the least squares does not converge from any start.
    """
    from scipy.optimize import least_squares

    names, kinds, f, jac = law_functions(law)
    v, F = np.asarray(velocity, dtype=float), np.asarray(force, dtype=float)
    if v.size < len(names):
        raise InputDataError(f"{where}: {v.size} point(s), and the {law} law has {len(names)} parameters "
                             f"({', '.join(names)}): measure more velocities")
    obj = _common().damper_law(law)
    sided = hasattr(obj, "c1_bump") or hasattr(obj, "bump")  # a law with a side of its own each way
    for side, mask in (("bump", v < 0), ("rebound", v > 0)):
        if sided and not mask.any():
            raise InputDataError(f"{where}: no {side} point, and the {law} law has {side} parameters: measure both "
                                 f"directions")
    scale0 = _starts(law, names, kinds, v, F)[0]
    lower = np.array([1e-4 if k == "velocity" else 0.0 for k in kinds]) / scale0
    upper = np.array([10.0 if k == "velocity" else np.inf for k in kinds]) / scale0

    def resid(x):
        return np.asarray(f(v, list(x * scale0)), dtype=float) * np.ones_like(v) - F

    def jacobian(x):
        cols = jac(v, list(x * scale0))
        return np.column_stack([np.asarray(c, dtype=float) * np.ones_like(v) for c in cols]) * scale0

    best = None
    for x0 in _starts(law, names, kinds, v, F):
        z0 = np.clip(x0 / scale0, lower + 1e-9, np.where(np.isfinite(upper), upper - 1e-9, np.inf))
        r = least_squares(resid, z0, jac=jacobian, bounds=(lower, upper), method="trf", x_scale="jac",
                          xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2000)
        if r.status > 0 and (best is None or r.cost < best.cost):
            best = r
    if best is None:
        raise LawFitError(f"{where}: the least squares of the {law} law did not converge from any start "
                          f"({len(KNEE_STARTS)} knee velocities tried)")
    res = resid(best.x)
    k = int(np.argmax(np.abs(res)))
    worst = {"velocity_m_s": float(v[k]), "force_N": float(F[k]), "residual_N": float(res[k]),
             "line": int(lines[k]) if lines is not None else None}
    return LawFit(law, {n: float(x) for n, x in zip(names, best.x * scale0)},
                  float(np.sqrt(np.mean(res ** 2))), worst, int(v.size))


def fit_settings(data, law: str, progress=None) -> list[LawFit]:
    """Fit ``law`` to every setting of a dyno file's data.

    Parameters
    ----------
    data : DynoData
        From :func:`~damper_casadi.dyno.data.read_dyno`.
    law : str
        One of :func:`law_names`.
    progress : callable, optional
        Called with a line of text every few seconds.

    Returns
    -------
    list of LawFit
        One per setting, in ``data.settings`` order (:func:`fit_law`)."""
    import time

    from damper_casadi import interrupt

    out, last = [], time.perf_counter()
    for i, s in enumerate(data.settings, 1):
        interrupt.check("the dyno fit")
        out.append(fit_law(law, s.velocity, s.force, s.rows, f"dyno file '{data.path}', setting {data.label(s.setting)}"))
        if progress is not None and (time.perf_counter() - last > 3.0 or i == len(data.settings)):
            progress(f"  {law}: {i}/{len(data.settings)} settings fitted")
            last = time.perf_counter()
    return out
