"""Your own constraints on a lap fit, written in Python against the NLP's own CasADi symbols.

A problem file's constraints are a menu (term bounds, ``c2 <= c1``, damper-curve limits, wheel
travel). Anything else (a peak damper force, a pitch angle under braking, a load a bracket can
take) is a function of the lap NLP::

    def peak_force(nlp):                       # nlp: a LapNLP
        F = nlp.output("damper_lf.force")      # 1 x N: the output at every step of the lap
        return F, -1500.0, 1500.0              # (expression, lower, upper), or a list of them

    result = problem.subject_to(peak_force, "peak front-left damper force").solve()
    result.constraints["peak front-left damper force"]   # active rows, multipliers, range

:meth:`FitProblem.subject_to <damper_casadi.fit.problem.FitProblem.subject_to>` keeps the
function with the problem, so every solve of it (multi-start, the polish, the re-solve at half
the step) has the constraint; the transcription calls it once with a probe to learn which
outputs and states it reads (so that the step carries them: per-sample outputs in multiple
shooting, tangent sweeps of the compiled single-shooting lap), then with the real symbols.
The expressions are CasADi MX of the free parameters (``theta``) and, through the lap's
outputs, of everything the NLP integrates; Ipopt sees them with exact first derivatives.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from damper_casadi.errors import DamperCasadiError


class ConstraintError(DamperCasadiError):
    """An own constraint is malformed: not callable, a name given twice, an unknown output or
    parameter, an expression that is not CasADi, bounds of the wrong shape."""


class LapNLP:
    """What an own constraint sees of a problem's lap NLP (CasADi MX symbols).

    Attributes
    ----------
    N : int
        Steps of the lap (each output's samples: the state at each step's start).
    t : array (N,)
        Their times [s].
    free : tuple of str
        The free parameters.
    """

    def __init__(self, transcription, pfull, rows: dict | None):
        self._tr, self._p, self._rows = transcription, pfull, rows
        self.asked: list[str] = []
        self.N = transcription.N
        self.t = np.asarray(transcription.problem.fit_inputs()[0].t)[: self.N]
        self.free = tuple(transcription.free_names)

    def theta(self, name: str) -> ca.MX:
        """A parameter's value [SI]: a free parameter's NLP variable, or a fixed value."""
        names = list(self._tr.dyn.param_names)
        if name not in names:
            raise ConstraintError(f"own constraint: no parameter '{name}'; parameters: {', '.join(names)}")
        return self._p[names.index(name)]

    def output(self, name: str) -> ca.MX:
        """A model output (or a state, by its name) at every step's start: 1 x N."""
        dyn = self._tr.dyn
        if name not in dyn.output_names and name not in dyn.state_names:
            raise ConstraintError(f"own constraint: no output or state '{name}'; outputs: "
                                  f"{', '.join(dyn.output_names)}; states: {', '.join(dyn.state_names)}")
        if self._rows is None:  # the probe: which rows the step must carry
            if name not in self.asked:
                self.asked.append(name)
            return ca.MX.sym(name, 1, self.N)
        return self._rows[name]

    state = output


def check_own(own) -> tuple:
    """``own`` as ``((name, fn), ...)``, each name once and each ``fn`` callable."""
    out, seen = [], set()
    for item in own:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str) and callable(item[1])):
            raise ConstraintError(f"own constraints are (name, function) pairs; got {item!r}")
        if item[0] in seen:
            raise ConstraintError(f"own constraint '{item[0]}' is given twice; give each its own name")
        seen.add(item[0])
        out.append(item)
    return tuple(out)


def probe(transcription, own) -> list[str]:
    """The outputs and states the constraints read (each once, in order)."""
    names: list[str] = []
    for name, fn in own:
        nlp = LapNLP(transcription, ca.MX.sym("p", len(transcription.dyn.param_names)), None)
        _parts(name, fn(nlp))
        names += [n for n in nlp.asked if n not in names]
    return names


def _parts(name: str, got) -> list[tuple]:
    """A constraint function's return as ``[(expr, lower, upper), ...]``."""
    if isinstance(got, tuple) and len(got) == 3 and not isinstance(got[0], tuple):
        got = [got]
    try:
        parts = list(got)
    except TypeError:
        parts = None
    if not parts or not all(isinstance(p, tuple) and len(p) == 3 for p in parts):
        raise ConstraintError(f"own constraint '{name}': return (expression, lower, upper) or a list of them "
                              f"(None for a side without a bound); got {got!r}")
    out = []
    for expr, lo, hi in parts:
        if not isinstance(expr, (ca.MX, ca.SX, ca.DM)):
            raise ConstraintError(f"own constraint '{name}': the expression is a {type(expr).__name__}, not a CasADi "
                                  f"expression of the LapNLP's symbols")
        out.append((ca.vec(ca.MX(expr)), lo, hi))
    return out


def append(transcription, own, pfull, rows: dict, g, lbg, ubg) -> dict:
    """Each constraint's rows appended to ``g`` (and its bounds); returns name -> (first row,
    last row + 1, lower, upper) of the whole ``g`` after the ones already there."""
    start = sum(int(np.size(a)) for a in lbg)
    where = {}
    for name, fn in own:
        first = start
        for expr, lo, hi in _parts(name, fn(LapNLP(transcription, pfull, rows))):
            n = expr.numel()
            g.append(expr)
            lbg.append(_bound(name, lo, n, -np.inf))
            ubg.append(_bound(name, hi, n, np.inf))
            start += n
        where[name] = (first, start)
    return where


def _bound(name: str, b, n: int, default: float) -> np.ndarray:
    """A bound as ``n`` numbers: None (no bound), one number, or one per row."""
    if b is None:
        return np.full(n, default)
    a = np.asarray(b, dtype=float).ravel()
    if a.size == 1:
        return np.full(n, float(a[0]))
    if a.size != n:
        raise ConstraintError(f"own constraint '{name}': a bound of {a.size} numbers for an expression of {n} rows; "
                              f"give one number or one per row")
    return a


def summary(where: dict, g, lam_g, lbg, ubg) -> dict:
    """Each own constraint at the optimum: its rows, the range of its expression, the rows on a
    bound (within 1e-6 of the bound's size) and the largest multiplier (Ipopt's, of the
    normalised objective: non-zero where the constraint holds the optimum back)."""
    g, lam = np.asarray(g, dtype=float).ravel(), np.asarray(lam_g, dtype=float).ravel()
    out = {}
    for name, (a, b) in where.items():
        v, lo, hi, mu = g[a:b], lbg[a:b], ubg[a:b], lam[a:b]
        tol = 1e-6 * np.maximum(1.0, np.maximum(np.where(np.isfinite(lo), np.abs(lo), 0),
                                                np.where(np.isfinite(hi), np.abs(hi), 0)))
        on = (np.abs(v - lo) <= tol) | (np.abs(v - hi) <= tol)
        out[name] = {"rows": int(b - a), "min": float(v.min()), "max": float(v.max()),
                     "active_rows": int(on.sum()), "max_abs_multiplier": float(np.max(np.abs(mu), initial=0.0)),
                     "active": bool(on.any() and np.max(np.abs(mu[on]), initial=0.0) > 0.0)}
    return out

