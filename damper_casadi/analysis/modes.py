"""Undamped natural frequencies and mode shapes (thesis Eq. 4.12-4.14).

``K u = omega^2 M u`` is solved as a symmetric-definite generalised eigenproblem. Shapes
are normalised so that the largest component is +1 (the first of equal-magnitude
components, to make the sign deterministic; the thesis prints some modes with the
opposite overall sign, which describes the same mode). Each mode is labelled by its
primary motion from how its kinetic energy ``M_jj u_j^2`` splits between the body
coordinates (heave, roll, pitch) and the wheels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from damper_casadi.errors import AnalysisError


def _number(x: float) -> str:
    """Four decimals, or four significant digits where four decimals would print a nonzero
    frequency as 0.0000 (a 1e30 kg body on a 1 kN/m spring: 3.162e-14 rad/s)."""
    return f"{x:.4f}" if not (0 < abs(x) < 5e-5) else f"{x:.4g}"


@dataclass(frozen=True)
class Mode:
    """One undamped mode.

    Attributes
    ----------
    omega_sq : float
        Eigenvalue ``omega^2`` [rad^2/s^2].
    omega : float
        Natural frequency [rad/s].
    freq_hz : float
        Natural frequency [Hz].
    shape : dict of str to float
        Mode shape by coordinate name, largest component +1.
    label : str
        Primary motion.
    energy : dict of str to float
        Fraction of the mode's kinetic energy in each coordinate.
    """

    omega_sq: float
    omega: float
    freq_hz: float
    shape: dict
    label: str
    energy: dict

    def to_dict(self) -> dict:
        return {
            "omega_rad_s": self.omega,
            "freq_hz": self.freq_hz,
            "omega_sq": self.omega_sq,
            "shape": dict(self.shape),
            "label": self.label,
        }


@dataclass(frozen=True)
class ModalResult:
    """All modes of a model, sorted by frequency.

    ``raw_units`` is True for a parameter set in the thesis's unit-inconsistent raw
    convention: its frequencies are not physical rad/s.
    """

    modes: tuple
    coordinates: tuple
    raw_units: bool = False

    def __repr__(self) -> str:
        f = ", ".join(f"{m.label} {_number(m.freq_hz)} Hz" for m in self.modes)
        return f"ModalResult({len(self.modes)} modes: {f}{'; raw units' if self.raw_units else ''})"

    def _repr_html_(self) -> str:
        """The table of :meth:`format_table` as HTML (Jupyter): frequency, label and shape."""
        import html

        names = [c.name for c in self.coordinates]
        head = "".join(f"<th>{html.escape(n)}</th>" for n in names)
        rows = "".join(
            f"<tr><td>{i}</td><td>{_number(m.omega)}</td><td>{_number(m.freq_hz)}</td><td>{html.escape(m.label)}</td>"
            + "".join(f"<td>{m.shape[n]:+.4f}</td>" for n in names) + "</tr>" for i, m in enumerate(self.modes, 1))
        note = "<p>raw thesis units: these frequencies are not physical</p>" if self.raw_units else ""
        return (f"<table><tr><th>mode</th><th>omega [rad/s]</th><th>f [Hz]</th><th>label</th>{head}</tr>{rows}"
                f"</table>{note}")

    @property
    def unstable(self) -> list:
        """The modes of negative stiffness (``omega_sq < 0``: they diverge, not oscillate)."""
        return [m for m in self.modes if m.label.startswith("UNSTABLE")]

    @property
    def omegas(self) -> np.ndarray:
        return np.array([m.omega for m in self.modes])

    @property
    def shapes(self) -> np.ndarray:
        """Shapes as columns, in coordinate order."""
        names = [c.name for c in self.coordinates]
        return np.array([[m.shape[n] for m in self.modes] for n in names])

    def to_list(self) -> list[dict]:
        return [m.to_dict() for m in self.modes]

    def format_table(self) -> str:
        names = [c.name for c in self.coordinates]
        unit = "rad/s (raw units)" if self.raw_units else "rad/s"
        head = f"{'i':>2}  {'omega [' + unit + ']':>22}  {'f [Hz]':>9}  {'label':<46}  shape {{{', '.join(names)}}}"
        lines = [head, "-" * len(head)]
        for i, m in enumerate(self.modes, 1):
            shape = ", ".join(f"{m.shape[n]:+.4f}" for n in names)
            lines.append(f"{i:>2}  {_number(m.omega):>22}  {_number(m.freq_hz):>9}  {m.label:<46}  {{{shape}}}")
        if self.raw_units:
            lines.append(
                "note: raw thesis units (slug, lbf/in, lb*in^2 mixed) -- these frequencies are not physical"
            )
        return "\n".join(lines)


def normalise_shape(u: np.ndarray, rtol: float = 1e-6) -> np.ndarray:
    """Scale so the largest-magnitude component is +1 (first of ties)."""
    a = np.abs(u)
    top = a.max()
    if top == 0:
        return u
    j = int(np.nonzero(a >= top * (1 - rtol))[0][0])
    return u / u[j]


def _mirror_pair(coordinates, j: int, frac) -> tuple[str, str, int] | None:
    """``(base, axle, k)`` where coordinate ``j`` is named for a left or right corner
    (``node1_lf``) and its mirror ``k`` (``node1_rf``) carries at least a quarter of its energy:
    the pair's base name (``node1``), its axle (``front``) and the mirror's index; else None."""
    name = coordinates[j].name
    if not (len(name) > 3 and name[-3] == "_" and name[-2] in "lr" and name[-1] in "fr"):
        return None
    mirror = name[:-2] + ("r" if name[-2] == "l" else "l") + name[-1]
    names = [c.name for c in coordinates]
    if mirror not in names or frac[names.index(mirror)] < 0.25 * frac[j]:
        return None
    return name[:-3], "front" if name[-1] == "f" else "rear", names.index(mirror)


def label_mode(shape: np.ndarray, M: np.ndarray, coordinates) -> tuple[str, dict]:
    """Label a mode by its primary motion; returns (label, kinetic-energy fractions)."""
    e = np.diag(M) * shape**2
    total = e.sum()
    frac = e / total if total > 0 else e
    energy = {c.name: float(f) for c, f in zip(coordinates, frac)}
    body_roles = ("heave", "roll", "pitch")
    body: dict[str, float] = {}
    for c, f in zip(coordinates, frac):
        if c.role in body_roles:
            body[c.role] = body.get(c.role, 0.0) + f
    wheel_idx = [j for j, c in enumerate(coordinates) if c.role == "wheel"]
    wheel_e = sum(frac[j] for j in wheel_idx)
    other_e = 1.0 - wheel_e - sum(body.values())
    if body and sum(body.values()) >= max(wheel_e, other_e):
        ranked = sorted(body.items(), key=lambda kv: -kv[1])
        parts = [ranked[0][0]] + [r for r, f in ranked[1:] if f >= 0.25 * ranked[0][1]]
        return " + ".join(parts), energy
    if not wheel_idx or other_e > wheel_e:
        j = int(np.argmax(frac))
        pair = _mirror_pair(coordinates, j, frac)
        if pair is not None:   # a left and right strut node moving together: named as a wheel pair is
            base, axle, k = pair
            same = np.sign(shape[j]) == np.sign(shape[k])
            return f"{base} {axle}, " + ("in phase" if same else "out of phase (left vs right)"), energy
        return f"{coordinates[j].name}", energy
    amps = np.array([shape[j] for j in wheel_idx])
    top = np.abs(amps).max()
    active = [(coordinates[j], shape[j]) for j in wheel_idx if abs(shape[j]) >= 0.25 * top]
    if len(wheel_idx) == 1:
        return "wheel hop", energy
    if len(active) == 1:
        c = active[0][0]
        where = " ".join(x for x in (c.side, c.axle) if x) or c.name
        return f"{where} wheel hop", energy
    signs = {c.name: np.sign(v) for c, v in active}
    axles = {c.axle for c, _ in active}
    sides = {c.side for c, _ in active}
    if len(axles) == 1 and len(active) == 2:
        axle = next(iter(axles))
        prefix = f"{axle} wheel hop" if axle else "wheel hop"
        same = len(set(signs.values())) == 1
        return (f"{prefix}, in phase" if same else f"{prefix}, out of phase (left vs right)"), energy
    if len(active) == 2 and len(sides) == 1:
        side = next(iter(sides))
        same = len(set(signs.values())) == 1
        return (f"{side} wheel hop, " + ("in phase" if same else "front vs rear")), energy
    if len(set(signs.values())) == 1:
        return "wheel hop, all in phase", energy

    def group_sign(key, val):
        s = [np.sign(v) for c, v in active if getattr(c, key) == val]
        return s[0] if s and len(set(s)) == 1 else 0

    if {c.axle for c, _ in active} == {"front", "rear"} and group_sign("axle", "front") * group_sign("axle", "rear") < 0:
        return "wheel hop, front vs rear", energy
    if {c.side for c, _ in active} == {"left", "right"} and group_sign("side", "left") * group_sign("side", "right") < 0:
        return "wheel hop, left vs right", energy
    return "wheel hop, diagonal (warp)", energy


def modal_analysis(M, K, coordinates, raw_units: bool = False, ideal: bool = False) -> ModalResult:
    """Natural frequencies and mode shapes of ``M qdd + K q = 0``.

    Parameters
    ----------
    M, K : array_like
        Mass and stiffness matrices about static equilibrium (n x n).
    coordinates : sequence of Coordinate
        For names and roles, in matrix order.
    raw_units : bool
        Flag results from the thesis's raw, unit-inconsistent parameter set.
    ideal : bool
        Allow a singular ``M`` and ``K`` (ideal strut networks: massless nodes, nodes no spring
        holds): the modes are the finite, nonzero eigenvalues of the pencil; the infinite ones
        (massless motions) and the zero ones (unheld positions) are not modes. Implied where a
        coordinate is not ``held`` (a strut node no spring holds).

    Raises
    ------
    AnalysisError
        When ``M`` is not symmetric positive definite (a massless coordinate) or the
        sizes disagree.
    """
    M = np.asarray(M, dtype=float)
    K = np.asarray(K, dtype=float)
    n = len(coordinates)
    if M.shape != (n, n) or K.shape != (n, n):
        raise AnalysisError(f"M {M.shape} and K {K.shape} must both be {n} x {n}")
    ideal = ideal or any(not getattr(c, "held", True) for c in coordinates)  # a node no spring holds
    if ideal and (np.linalg.matrix_rank(M) < n or np.linalg.matrix_rank(K) < n):
        return _ideal_modes(M, K, coordinates, raw_units)
    massless = [c.name for c, d in zip(coordinates, np.diag(M)) if not d > 0]
    if massless:
        raise AnalysisError(
            f"mass matrix has no positive mass on coordinate(s) {', '.join(massless)}"
        )
    Ms = (M + M.T) / 2
    Ks = (K + K.T) / 2
    try:
        w2, V = scipy.linalg.eigh(Ks, Ms)
    except np.linalg.LinAlgError as e:
        raise AnalysisError(f"mass matrix is not positive definite: {e}") from None
    modes = []
    scale = max(float(np.max(np.abs(w2))), 1e-300)
    for i in range(n):
        u = normalise_shape(V[:, i])
        label, energy = label_mode(u, Ms, coordinates)
        om2 = float(w2[i])
        if om2 < -1e-9 * scale:
            # a negative stiffness: no oscillation, a divergence at rate sqrt(-omega^2), which
            # a frequency of 0 would hide
            label = f"UNSTABLE (negative stiffness, diverges at {np.sqrt(-om2):.4g} 1/s): {label}"
            om = float("nan")
        else:
            om = float(np.sqrt(om2)) if om2 > 0 else 0.0
        modes.append(
            Mode(
                omega_sq=om2,
                omega=om,
                freq_hz=om / (2 * np.pi),
                shape={c.name: float(x) for c, x in zip(coordinates, u)},
                label=label,
                energy=energy,
            )
        )
    return ModalResult(tuple(modes), tuple(coordinates), raw_units)


def _ideal_modes(M, K, coordinates, raw_units: bool) -> ModalResult:
    """:func:`modal_analysis` of a pencil with massless and unheld directions (``ideal``)."""
    Ms, Ks = (M + M.T) / 2, (K + K.T) / 2
    w2, V = scipy.linalg.eig(Ks, Ms)
    finite = np.isfinite(w2) & (np.abs(np.imag(w2)) <= 1e-9 * np.maximum(1.0, np.abs(w2)))
    top = max(float(np.max(np.abs(w2[finite].real))), 1e-300) if finite.any() else 1.0
    modes = []
    for i in sorted(np.flatnonzero(finite & (np.abs(w2) > 1e-9 * top)), key=lambda j: w2[j].real):
        om2 = float(w2[i].real)
        u = normalise_shape(np.real(V[:, i]))
        label, energy = label_mode(u, Ms, coordinates)
        om = float(np.sqrt(om2)) if om2 > 0 else float("nan")
        modes.append(Mode(omega_sq=om2, omega=om, freq_hz=om / (2 * np.pi),
                          shape={c.name: float(x) for c, x in zip(coordinates, u)}, label=label, energy=energy))
    return ModalResult(tuple(modes), tuple(coordinates), raw_units)


# --- modal damping of a damped car --------------------------------------------------------

#: a mode damped more than this many times critically is locked: the suspension hardly moves
#: in it and the car rides on its tyres (a wheel-hop or ride mode at twice critical damping
#: turns into an over-damped pole and a lightly damped body-on-tyres mode)
LOCKED_DAMPING_RATIO = 2.0


def high_speed_values(model, values: dict) -> tuple[dict | None, str]:
    """``values`` with each damper law's rest slope set to its high-speed slope (the law's
    ``high_speed_pairs``: a knee's ``c1`` to its ``c2``), and a note; None when a law has no
    such pairs (the spline law) or a rest slope is not one parameter."""
    import sympy as sp

    from damper_casadi.symbolic.elements import Damper

    out = dict(values)
    for e in model.topology.elements:
        if not isinstance(e, Damper):
            continue
        pairs = getattr(e.law, "high_speed_pairs", None)
        if pairs is None:
            return None, f"damper '{e.name}' ({type(e.law).__name__}) has no high-speed slope parameter"
        for lo, hi in pairs:
            if not isinstance(lo, sp.Symbol):
                return None, f"damper '{e.name}': its rest slope {lo} is not one parameter"
            hi = sp.sympify(hi)
            out[lo.name] = float(hi.subs({s: values[s.name] for s in hi.free_symbols}))
    return out, "each damper's rest slope set to its high-speed slope"


def _modal_ratios(model, values: dict, modes: ModalResult) -> list[float | None]:
    """Each undamped mode's damping ratio ``u' C u / (2 omega u' M u)`` (the modal damping of
    the linearisation's ``C``, its cross-coupling between modes left out)."""
    from damper_casadi.analysis.linear import linearise

    lm = linearise(model, values)
    M, C = np.asarray(lm.M, dtype=float), np.asarray(lm.C, dtype=float)
    out: list[float | None] = []
    for i, m in enumerate(modes.modes):
        u = modes.shapes[:, i]
        if not m.omega > 1e-9:
            out.append(None)
            continue
        out.append(float(u @ C @ u / (2 * m.omega * (u @ M @ u))))
    return out


def modal_damping(model, values: dict | None = None) -> dict:
    """The car's undamped modes at ``values`` with each mode's damping ratio at the dampers'
    low-speed slopes (the linearisation about rest) and at their high-speed slopes, and the
    modes damped past :data:`LOCKED_DAMPING_RATIO` (a locked suspension); and the damped car's
    modes at both (``damped``, :func:`damped_modes_table`: what still oscillates, and where its
    strain energy is) with their ``flags`` (:func:`damped_flags`: a body riding on its tyres, a
    nearly undamped mode). JSON-ready.

    Raises
    ------
    AnalysisError
        When the model has no modes to speak of (a massless coordinate).
    """
    from damper_casadi.analysis.linear import linearise

    vals = dict(model.values)
    vals.update(values or {})
    lm = linearise(model, vals)
    modes = modal_analysis(lm.M, lm.K, model.topology.coordinates, raw_units=not model.parameters.is_si)
    low = _modal_ratios(model, vals, modes)
    hv, note = high_speed_values(model, vals)
    high = _modal_ratios(model, hv, modes) if hv is not None else [None] * len(low)
    rows, locked = [], []
    for m, zl, zh in zip(modes.modes, low, high):
        rows.append({"label": m.label, "freq_hz": m.freq_hz, "damping_ratio_low_speed": zl,
                     "damping_ratio_high_speed": zh})
        worst = max((z for z in (zl, zh) if z is not None), default=None)
        if worst is not None and worst > LOCKED_DAMPING_RATIO:
            at = "low" if zl is not None and zl >= (zh or 0) else "high"
            locked.append(f"{m.label} ({m.freq_hz:.2f} Hz): damping ratio {worst:.2f} at the {at}-speed slopes "
                          f"(above {LOCKED_DAMPING_RATIO:g}: the suspension is locked in this mode, the car "
                          f"rides on its tyres)")
    damped = {"low_speed": damped_modes_table(model, vals)}
    if hv is not None:
        damped["high_speed"] = damped_modes_table(model, hv)
    if "high_speed" in damped and not same_modes(damped["low_speed"], damped["high_speed"]):
        flags = damped_flags(damped["low_speed"], "low-speed slopes") + \
            damped_flags(damped["high_speed"], "high-speed slopes")
    else:  # one slope (a linear law, or c1 = c2): one set of flags
        flags = damped_flags(damped["low_speed"], "low- and high-speed slopes" if "high_speed" in damped
                             else "low-speed slopes")
    return {"modes": rows, "locked": locked, "locked_ratio": LOCKED_DAMPING_RATIO, "high_speed": note,
            "raw_units": modes.raw_units, "damped": damped, "flags": flags,
            "thresholds": {"rides_on_tyres_share": RIDES_ON_TYRES_SHARE,
                           "nearly_undamped_ratio": NEARLY_UNDAMPED_RATIO}}


# --- the damped car: its modes as the eigenvalues of the damped linearisation -------------

#: a body mode (heave, roll, pitch) that still oscillates with more than this share of its strain
#: energy in the tyres rides on its tyres: its suspension hardly deflects (the dampers hold it)
RIDES_ON_TYRES_SHARE = 0.5

#: a mode damped less than this is nearly undamped (a wheel hop left to ring on its tyre)
NEARLY_UNDAMPED_RATIO = 0.05


def strain_matrices(model, values: dict, q0) -> tuple[np.ndarray, np.ndarray]:
    """``(K_suspension, K_tyres)``: the stiffness the car's springs (wheel springs, anti-roll
    bars, strut springs) and its tyres contribute about ``q0``, each element's rate times the
    outer product of its deflection's gradient, so ``q' K q / 2`` is a motion's strain energy in
    each. Bump stops (no rate at the ride height) and the tyres' lift-off are left out."""
    n = len(model.topology.coordinates)
    out = [np.zeros((n, n)), np.zeros((n, n))]
    names, parts = _strain_parts(model)
    args = [float(x) for x in q0] + [float(values[k]) for k in names]
    for which, grad, rate in parts:
        g = np.array(grad(*args), dtype=float).ravel()
        out[which] += float(rate(*args)) * np.outer(g, g)
    return out[0], out[1]


_STRAIN_PARTS: dict = {}


def _strain_parts(model):
    """Each spring's and tyre's ``(0 suspension / 1 tyre, gradient, rate)`` as NumPy functions of
    the coordinates and the parameters (derived once per topology: SymPy's differentiation is the
    slow part)."""
    import sympy as sp

    from damper_casadi.symbolic.elements import Spring, Tyre

    top = model.topology
    key = (id(top), top.name)
    hit = _STRAIN_PARTS.get(key)
    if hit is not None and hit[0] is top:
        return hit[1]
    syms = [c.symbol for c in top.coordinates]
    params = sorted({s for e in top.elements if isinstance(e, (Spring, Tyre))
                     for s in sp.sympify(e.extension if isinstance(e, Spring) else e.point).free_symbols
                     | sp.sympify(e.k if isinstance(e, Spring) else e.k_t).free_symbols} - set(syms),
                    key=lambda x: x.name)
    parts = []
    for e in top.elements:
        if isinstance(e, Spring):
            expr, rate, which = sp.sympify(e.extension), sp.sympify(e.k), 0
        elif isinstance(e, Tyre):
            expr, rate, which = sp.sympify(e.point), sp.sympify(e.k_t), 1
        else:
            continue
        grad = sp.Matrix([sp.diff(expr, q) for q in syms])
        parts.append((which, sp.lambdify([*syms, *params], grad, "numpy"), sp.lambdify([*syms, *params], rate, "numpy")))
    names = [p.name for p in params]
    if len(_STRAIN_PARTS) > 32:
        _STRAIN_PARTS.clear()
    _STRAIN_PARTS[key] = (top, (names, parts))
    return names, parts


def damped_modes_table(model, values: dict) -> list[dict]:
    """The damped car's modes at ``values``: the eigenvalues ``s`` of its linearisation
    ``M q'' + C q' + K q = 0`` (one per oscillating pair, each over-damped real pole alone),
    sorted by natural frequency, each with the undamped mode it comes from (``label``, by the
    projection of its shape), its natural frequency ``|s|/2 pi`` and damping ratio ``-Re s/|s|``,
    whether it oscillates, its share of kinetic energy in the body's coordinates and its share of
    strain energy in the suspension's springs against the tyres. JSON-ready."""
    from damper_casadi.analysis.linear import linearise

    lm = linearise(model, values)
    M, C, K = (np.asarray(x, dtype=float) for x in (lm.M, lm.C, lm.K))
    n = M.shape[0]
    coords = model.topology.coordinates
    undamped = modal_analysis(M, K, coords, raw_units=not model.parameters.is_si)
    Ks, Kt = strain_matrices(model, values, lm.q0)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    w, V = np.linalg.eig(A)
    body = np.array([c.role in ("heave", "roll", "pitch") for c in coords])
    rows = []
    for j in np.argsort(np.abs(w)):
        s = w[j]
        if s.imag < -1e-9 * max(abs(s), 1.0):
            continue  # the conjugate of a pair kept once
        q = V[:n, j]
        q = q / q[np.argmax(np.abs(q))]
        kinetic = np.real(np.conj(q) * (M @ q))
        es, et = float(np.real(np.conj(q) @ Ks @ q)), float(np.real(np.conj(q) @ Kt @ q))
        # (fewer undamped modes than coordinates where a node's free motion is no mode: the
        # shapes' least-squares coordinates of q)
        S = undamped.shapes
        proj = np.abs(np.linalg.solve(S, q) if S.shape[0] == S.shape[1] else np.linalg.lstsq(S, q, rcond=None)[0])
        mag = abs(s)
        rows.append({
            "label": undamped.modes[int(np.argmax(proj))].label,
            "freq_hz": float(mag / (2 * np.pi)),
            "damped_freq_hz": float(abs(s.imag) / (2 * np.pi)),
            "damping_ratio": float(-s.real / mag) if mag > 0 else None,
            "oscillates": bool(abs(s.imag) > 1e-9 * max(mag, 1.0)),
            "body_share": float(kinetic[body].sum() / kinetic.sum()) if kinetic.sum() > 0 else 0.0,
            "suspension_share": es / (es + et) if es + et > 0 else None,
            "eigenvalue": [float(s.real), float(s.imag)],
        })
    return rows


def same_modes(a: list[dict], b: list[dict]) -> bool:
    """Two damped-mode tables with the same eigenvalues to 1e-4 (the dampers' two slopes equal,
    or as good as: an optimum with both slopes on a bound)."""
    return len(a) == len(b) and all(np.allclose(x["eigenvalue"], y["eigenvalue"], rtol=1e-4, atol=1e-9)
                                    for x, y in zip(a, b))


def damped_flags(rows: list[dict], where: str) -> list[str]:
    """The damped modes of ``rows`` (:func:`damped_modes_table`) a suspension engineer would
    want to hear about: a body mode that rides on its tyres (oscillating, from a body mode of the
    undamped car, its body share at least half, more than :data:`RIDES_ON_TYRES_SHARE` of its
    strain energy in the tyres) and a
    nearly undamped mode (damping ratio below :data:`NEARLY_UNDAMPED_RATIO`)."""
    out = []
    for r in rows:
        z, share = r["damping_ratio"], r["suspension_share"]
        body = r["body_share"] >= 0.5 and "wheel hop" not in r["label"]
        if r["oscillates"] and body and share is not None and 1 - share > RIDES_ON_TYRES_SHARE:
            out.append(f"RIDES ON ITS TYRES: {r['label']} ({r['freq_hz']:.2f} Hz, zeta {z:.2f}) at the {where}: "
                       f"{100 * (1 - share):.0f} % of its strain energy in the tyres, {100 * share:.0f} % in the "
                       f"suspension's springs (flagged past {100 * RIDES_ON_TYRES_SHARE:.0f} % in the tyres: the "
                       f"dampers hold the suspension and the body bounces on its tyres)")
        if r["oscillates"] and z is not None and z < NEARLY_UNDAMPED_RATIO:
            out.append(f"NEARLY UNDAMPED: {r['label']} ({r['freq_hz']:.2f} Hz) at the {where}: damping ratio {z:.3f} "
                       f"(flagged below {NEARLY_UNDAMPED_RATIO:g}: it rings)")
    return out
