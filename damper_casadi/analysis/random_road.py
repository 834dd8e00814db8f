"""RMS response to a random road by covariance analysis, and frequency responses.

Road model. ISO 8608 gives the displacement PSD ``Gd(n) = Gd(n0) (n/n0)^-2`` [m^3] over
spatial frequency ``n`` [cycles/m]. At speed ``v`` the road's vertical *velocity* is then
white: one-sided PSD ``(2 pi n0)^2 Gd(n0) v`` [(m/s)^2/Hz], i.e. white noise of two-sided
intensity ``W = 2 pi^2 n0^2 Gd(n0) v`` [m^2/s] (``E[w(t) w(t+tau)] = W delta(tau)``). Every
road input of the model (each wheel's track) gets independent white velocity of intensity
``W``, except on a four-wheel car, whose inputs come from two tracks (``road_model="tracks"``,
the default there). Each track is white road velocity of intensity ``W``; left and right
are coherent at long wavelengths with a first-order coherence ``xi = 1/(1 + (omega/alpha)^2)``
whose half-coherence point matches the ISO class's coherence of the Chrono table (class B's
where the class has none), built as a common track plus a left-right difference that is
filtered below ``alpha``; each rear wheel sees its side's track delayed by
``wheelbase / speed`` (a Pade approximant of order :data:`PADE_ORDER`). Without the
coherence, a car with unequal front and rear tracks is driven in warp down to zero
frequency, which loads the tyres statically and has no stationary variance.

The road heights are integrated through a first-order high-pass at ``filter_hz``
(``zr' = -2 pi f_c zr + w``, default 0.01 Hz) so that the augmented system has a stationary
covariance; the outputs reported (suspension travel, dynamic tyre load, body acceleration)
have no static gain to the road height, so the filter changes their variance by a
relative ``O((f_c / f_body)^2)``, about 1e-4 at the default. The covariance ``P`` solves
``A P + P A^T + G W G^T = 0`` (``scipy.linalg.solve_continuous_lyapunov``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize
import sympy as sp

from damper_casadi.errors import AnalysisError
from damper_casadi.inputs.roads import N0, class_coherence, class_gd_n0

PADE_ORDER = 6
ROAD_MODELS = ("independent", "tracks")


def road_intensity(road_class: str | None = "B", speed: float = 20.0, gd_n0: float | None = None) -> float:
    """Two-sided white-noise intensity ``W`` [m^2/s] of the road's vertical velocity at
    ``speed`` [m/s] on ISO 8608 class ``road_class`` (or ``Gd(n0) = gd_n0`` [m^3])."""
    if not (np.isfinite(speed) and speed > 0):
        raise AnalysisError(f"speed must be positive [m/s], got {speed}")
    g0 = class_gd_n0(road_class) if gd_n0 is None else float(gd_n0)
    return 2.0 * np.pi**2 * N0**2 * g0 * float(speed)


@dataclass(frozen=True)
class ResponseOutputs:
    """Linear maps from the state (and road heights) to the reported outputs."""

    names: tuple
    units: tuple
    C: np.ndarray  # (no x nx)
    D: np.ndarray  # (no x nr): road-height feedthrough
    road_inputs: tuple


def road_inputs_of(ss, model=None) -> tuple:
    """The inputs that are road heights: those a tyre's road depends on (read from the
    topology; the naming convention ``road_<corner>``/``y`` without a model)."""
    model_name = getattr(model, "name", model) or "the model"
    if hasattr(model, "topology"):
        from damper_casadi.symbolic.elements import Tyre

        used = set()
        for e in model.topology.elements:
            if isinstance(e, Tyre):
                used |= {str(s) for s in e.road.free_symbols}
        names = tuple(n for n in ss.input_names if n in used)
    else:
        names = tuple(n for n in ss.input_names if n.startswith("road_") or n == "y")
    if not names:
        raise AnalysisError(f"model '{model_name}' has no road inputs (inputs: {', '.join(ss.input_names)}): "
                            "a random-road response needs a model driven by the road")
    return names


def response_outputs(model, ss, values: dict) -> ResponseOutputs:
    """Suspension travel (spring deflections), dynamic tyre loads and the body's vertical
    acceleration above each spring (plus the body coordinates' accelerations)."""
    from damper_casadi.symbolic.elements import Spring, Tyre

    road = road_inputs_of(ss, model)
    ridx = [ss.input_index(r) for r in road]
    n = ss.n
    springs = {f"{e.name}.deflection" for e in model.topology.elements if isinstance(e, Spring)}
    tyres = {f"{e.name}.load" for e in model.topology.elements if isinstance(e, Tyre)}
    names, units, C, D = [], [], [], []
    for i, (nm, un) in enumerate(zip(ss.output_names, ss.output_units)):
        if nm in springs:
            names.append(nm.replace(".deflection", ".travel"))
        elif nm in tyres:
            names.append(nm.replace(".load", ".dynamic_load"))
        else:
            continue
        units.append(un)
        C.append(ss.Cy[i])
        D.append(ss.Dy[i, ridx])
    # accelerations: qdd = A[n:] x + B[n:] u
    Aacc, Bacc = ss.A[n:], ss.B[n:][:, ridx]
    q = [c.symbol for c in model.topology.coordinates]
    subs = {s: values[s.name] for s in model.eom.p}
    subs.update({qi: float(v) for qi, v in zip(q, ss.x0[:n])})
    seen_tops = set()
    for e in model.topology.elements:
        # the vertical acceleration of each translational spring's upper end, named after a
        # real point: the bundled cars' body corners, else the coordinate it is, else the
        # spring's upper end (a torsional spring's end is an angle, not a point)
        if isinstance(e, Spring) and not e.angular:
            a = sp.sympify(e.a)
            grad = np.array([float(sp.diff(a, qi).subs(subs)) for qi in q])
            if not np.any(grad) or a in seen_tops:
                continue
            seen_tops.add(a)
            if e.name.startswith("spring_"):
                name = f"body_{e.name[len('spring_'):]}.acceleration"
            elif e.name == "spring":
                name = "body.acceleration"
            elif isinstance(a, sp.Symbol):
                name = f"{a.name}.acceleration"
            else:
                name = f"{e.name}.upper_end.acceleration"
            names.append(name)
            units.append("m/s^2")
            C.append(grad @ Aacc)
            D.append(grad @ Bacc)
    coords = model.topology.coordinates
    rotating = any(c.role in ("roll", "pitch") for c in coords)  # else the corner accelerations say it all
    for j, c in enumerate(coords):
        if rotating and c.role in ("heave", "roll", "pitch") and f"{c.name}.acceleration" not in names:
            names.append(f"{c.name}.acceleration")
            units.append(f"{c.unit}/s^2")
            C.append(Aacc[j])
            D.append(Bacc[j])
    return ResponseOutputs(tuple(names), tuple(units), np.array(C), np.array(D), road)


@dataclass(frozen=True)
class RMSResult:
    """RMS of each output [its unit] for white road velocity of intensity ``W`` [m^2/s]."""

    model: str
    rms: dict
    units: dict
    intensity: float
    road_inputs: tuple
    filter_hz: float
    speed: float | None = None
    road_class: str | None = None
    road_model: str = "independent"
    road_info: dict = field(default_factory=dict)
    raw_units: bool = False
    covariance: np.ndarray = field(default=None, repr=False)
    A: np.ndarray = field(default=None, repr=False)  # augmented system (state + road states)
    G: np.ndarray = field(default=None, repr=False)
    C: np.ndarray = field(default=None, repr=False)  # outputs from the augmented state
    weighting: str | None = None  # the ISO 2631-1 weighting of the "[Wk]" rows

    def to_dict(self) -> dict:
        return {"model": self.model, "intensity_m2_s": self.intensity, "speed_m_s": self.speed,
                "road_class": self.road_class, "road_inputs": list(self.road_inputs), "filter_hz": self.filter_hz,
                "road_model": self.road_model, "road": dict(self.road_info),
                "raw_units": self.raw_units, "weighting": self.weighting,
                "rms": {k: {"value": v, "unit": self.units[k]} for k, v in self.rms.items()}}

    def format_table(self) -> str:
        road = f"ISO 8608 class {self.road_class} at {self.speed:g} m/s, " if self.road_class else ""
        if self.road_model == "tracks":
            i = self.road_info
            how = (f"left and right tracks, coherent below {i['coherence_rad_s'] / (2 * np.pi):.3g} Hz (class "
                   f"{i['coherence_class']} coherence), rear wheels delayed {i['delay_s'] * 1000:.1f} ms")
        else:
            how = f"each of {', '.join(self.road_inputs)}"
        lines = [f"RMS response of {self.model} to random road ({road}W = {self.intensity:.4g} m^2/s white road "
                 f"velocity on {how})"]
        for k, v in self.rms.items():
            lines.append(f"  {k:<40} {v:>12.5g} {self.units[k]}")
        if self.weighting:
            from damper_casadi.analysis.iso2631 import WEIGHTINGS

            lines.append(f"[{self.weighting[0].upper()}{self.weighting[1]}]: frequency-weighted by "
                         f"{WEIGHTINGS[self.weighting]['what']} (a_w: below 0.315 m/s^2 not uncomfortable, 0.8-1.6 "
                         f"uncomfortable, above 2 extremely, Annex C)")
        if self.raw_units:
            lines.append("note: raw thesis units -- not physical")
        return "\n".join(lines)


def rms_response(model, intensity: float, values: dict | None = None, filter_hz: float = 0.01,
                 speed: float | None = None, road_class: str | None = None, road_model: str | None = None,
                 weighting: str | None = None) -> RMSResult:
    """Stationary RMS of travel, dynamic tyre load and body acceleration (see the module docstring).

    ``road_model`` is ``"independent"`` (one white track per road input) or ``"tracks"``
    (left/right tracks, rear delayed; needs ``speed``); by default ``"tracks"`` for a
    four-wheel car and ``"independent"`` otherwise. ``weighting`` (``"wk"``, ``"wd"``:
    :mod:`~damper_casadi.analysis.iso2631`) adds each translational acceleration's frequency-weighted
    RMS (``"<output> [Wk]"``, ISO 2631-1's ``a_w``): the weighting filter's states appended to
    the car's and the road's in the Lyapunov equation; angular accelerations are not weighted
    (ISO 2631-1 weights rotations by We)."""
    from damper_casadi.analysis.linear import state_space

    if not (np.isfinite(intensity) and intensity > 0):
        raise AnalysisError(f"road intensity must be positive [m^2/s], got {intensity}")
    vals = dict(model.values)
    vals.update(values or {})
    ss = state_space(model, vals)
    out = response_outputs(model, ss, vals)
    road_model = road_model or default_road_model(out.road_inputs)
    A, G, Cr, info = augmented(ss, out.road_inputs, filter_hz, road_model, model, speed, road_class)
    P = stationary_covariance(ss, A, G, intensity)
    Caug = np.hstack([out.C, out.D @ Cr])
    var = np.einsum("ij,jk,ik->i", Caug, P, Caug)
    rms = {k: float(np.sqrt(max(v, 0.0))) for k, v in zip(out.names, var)}
    units = dict(zip(out.names, out.units))
    key = None
    if weighting is not None:
        from damper_casadi.analysis.iso2631 import check_weighting

        key = check_weighting(weighting, "rms weighting")
    if key is not None:
        for i, (name, unit) in enumerate(zip(out.names, out.units)):
            if unit == "m/s^2":
                label = f"{name} [{key[0].upper()}{key[1:]}]"
                rms[label] = weighted_rms(key, A, G, Caug[i], intensity)
                units[label] = unit
    return RMSResult(model.name, rms, units, float(intensity), out.road_inputs,
                     filter_hz, speed, road_class, road_model, info, not model.parameters.is_si, P, A, G, Caug,
                     weighting=key)


def weighted_rms(weighting: str, A: np.ndarray, G: np.ndarray, c: np.ndarray, intensity: float) -> float:
    """The RMS of output ``y = c x`` of the system ``x' = A x + G w`` (white ``w`` of
    ``intensity``) through an ISO 2631-1 weighting filter: the filter's states appended and the
    stationary covariance of the whole solved (one Lyapunov equation)."""
    from damper_casadi.analysis.iso2631 import weighting_state_space

    Aw, Bw, Cw, _ = weighting_state_space(weighting)
    n, m = A.shape[0], Aw.shape[0]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A
    big[n:, :n] = Bw @ c.reshape(1, -1)
    big[n:, n:] = Aw
    Gb = np.vstack([G, np.zeros((m, G.shape[1]))])
    P = scipy.linalg.solve_continuous_lyapunov(big, -intensity * Gb @ Gb.T)
    cw = np.concatenate([np.zeros(n), Cw.ravel()])
    return float(np.sqrt(max(cw @ ((P + P.T) / 2) @ cw, 0.0)))


def pade_delay(tau: float, order: int = PADE_ORDER):
    """State space ``(A, B, C, D)`` of the Pade approximant of ``exp(-s tau)``."""
    import math

    import scipy.signal

    c = [math.factorial(2 * order - k) * math.factorial(order)
         / (math.factorial(2 * order) * math.factorial(k) * math.factorial(order - k)) for k in range(order + 1)]
    den = [c[k] * tau**k for k in range(order, -1, -1)]
    num = [c[k] * (-tau) ** k for k in range(order, -1, -1)]
    A, B, C, D = scipy.signal.tf2ss(num, den)
    # the companion form spans many decades (C ~ tau^-order): balance it for the Lyapunov solver
    _, T = scipy.linalg.matrix_balance(A, permute=False, separate=False)
    A, B, C = np.linalg.solve(T, A @ T), np.linalg.solve(T, B), C @ T
    s = np.sqrt(np.max(np.abs(C)) / max(np.max(np.abs(B)), 1e-300))
    return A, B * s, C / s, D


def _corner(name: str):
    tail = name.rsplit("_", 1)[-1]
    if len(tail) == 2 and tail[0] in "lr" and tail[1] in "fr":
        return tail[0], tail[1]
    return None


def default_road_model(road_inputs) -> str:
    corners = [_corner(r) for r in road_inputs]
    return "tracks" if all(corners) and {c[1] for c in corners} == {"f", "r"} else "independent"


def coherence_rate(road_class: str | None, track_width: float, speed: float) -> tuple[float, str]:
    """``alpha`` [rad/s] of the first-order left/right coherence ``xi = 1 / (1 + (omega/alpha)^2)``
    fitted to the ISO-class coherence ``(1 + (Omega B / omega_p)^2)^-p`` at its half-coherence
    point, and the class its parameters came from (class B where ``road_class`` has none)."""
    used = str(road_class).upper() if road_class else "B"
    coh = class_coherence(used)
    if coh is None:
        used, coh = "B", class_coherence("B")
    x_half = np.sqrt(2.0 ** (1.0 / coh["p"]) - 1.0)
    Omega_half = x_half * coh["omega_p"] / track_width ** coh["a"]  # rad/m
    return float(Omega_half * speed), used


def road_subsystem(road_inputs, filter_hz: float, road_model: str, model=None, speed: float | None = None,
                   road_class: str | None = None):
    """``(Ar, Gr, Cr, info)``: road states ``r' = Ar r + Gr w`` (``w`` white, intensity ``W``
    each), the road heights ``Cr r`` in ``road_inputs`` order, and what was assumed."""
    alpha_f = 2 * np.pi * filter_hz
    nr = len(road_inputs)
    if road_model == "independent":
        return -alpha_f * np.eye(nr), np.eye(nr), np.eye(nr), {}
    if road_model != "tracks":
        raise AnalysisError(f"road model {road_model!r}; allowed: {', '.join(ROAD_MODELS)}")
    corners = [_corner(r) for r in road_inputs]
    if not all(corners):
        raise AnalysisError(f"road model 'tracks' needs inputs named by corner (road_lf, road_lr, ...); got "
                            f"{', '.join(road_inputs)}")
    vals = model.values
    missing = [k for k in ("Lf", "Lr", "tf", "tr") if k not in vals]
    if missing:
        raise AnalysisError(f"road model 'tracks' needs {', '.join(missing)} of model '{model.name}'")
    if speed is None or not speed > 0:
        raise AnalysisError("road model 'tracks' needs the speed [m/s] for the front-to-rear delay")
    tau = (vals["Lf"] + vals["Lr"]) / speed
    alpha, used = coherence_rate(road_class, (vals["tf"] + vals["tr"]) / 2, speed)
    Ap, Bp, Cp, Dp = pade_delay(tau)
    npd = Ap.shape[0]
    # states: c_a, c_b, y, d, Pade(left), Pade(right); sources w1 (c_a), w2 (y), w3 (d)
    n = 4 + 2 * npd
    Ar = np.zeros((n, n))
    Gr = np.zeros((n, 3))
    Ar[0, 0] = -alpha_f
    Gr[0, 0] = np.sqrt(0.5)            # c_a: white velocity of intensity W/2
    Ar[1, 1] = -alpha_f
    Ar[1, 2] = 1.0                     # c_b' = y
    Ar[2, 2] = -alpha
    Gr[2, 1] = alpha * np.sqrt(0.5)    # y: low-passed white of intensity W/2
    Ar[3, 3] = -alpha
    Gr[3, 2] = np.sqrt(2.0)            # d = left - right: intensity 2W, coherent below alpha
    left = np.zeros(n)
    left[[0, 1]] = 1.0
    left[3] = 0.5
    right = left.copy()
    right[3] = -0.5
    rear = {}
    for k, (side, track) in enumerate((("l", left), ("r", right))):
        o = 4 + k * npd
        Ar[o:o + npd, o:o + npd] = Ap
        Ar[o:o + npd, :] += np.outer(Bp.ravel(), track)
        row = float(Dp.ravel()[0]) * track
        row[o:o + npd] += Cp.ravel()
        rear[side] = row
    Cr = np.zeros((nr, n))
    for i, (sd, ax) in enumerate(corners):
        Cr[i] = (left if sd == "l" else right) if ax == "f" else rear[sd]
    info = {"delay_s": tau, "coherence_rad_s": alpha, "coherence_class": used}
    return Ar, Gr, Cr, info


def road_mirror(road_inputs, road_model: str, n_states: int):
    """``(perm, sign)``: the road states of :func:`road_subsystem` under the left-right mirror
    (state ``i`` of the mirror image is ``sign[i]`` times state ``perm[i]``), or None where the
    inputs do not come in left-right pairs. ``tracks``: the common heights and their filter
    stay, the left-right difference changes sign, the tracks' delays trade places;
    ``independent``: each corner's filter trades places with its mirror's."""
    corners = [_corner(r) for r in road_inputs]
    if not all(corners):
        return None
    if road_model == "tracks":
        npd = (n_states - 4) // 2
        perm = [0, 1, 2, 3] + [4 + npd + k for k in range(npd)] + [4 + k for k in range(npd)]
        return np.array(perm), np.array([1.0, 1.0, 1.0, -1.0] + [1.0] * (2 * npd))
    where = {c: i for i, c in enumerate(corners)}
    try:
        perm = [where[("r" if side == "l" else "l", axle)] for side, axle in corners]
    except KeyError:
        return None
    return np.array(perm), np.ones(len(perm))


def augmented(ss, road_inputs, filter_hz: float, road_model: str = "independent", model=None,
              speed: float | None = None, road_class: str | None = None):
    """``(A_aug, G, Cr, info)``: the state plus the road states driven by white velocity."""
    ridx = [ss.input_index(r) for r in road_inputs]
    Ar, Gr, Cr, info = road_subsystem(road_inputs, filter_hz, road_model, model, speed, road_class)
    nx, nr = ss.A.shape[0], Ar.shape[0]
    A = np.zeros((nx + nr, nx + nr))
    A[:nx, :nx] = ss.A
    A[:nx, nx:] = ss.B[:, ridx] @ Cr
    A[nx:, nx:] = Ar
    G = np.vstack([np.zeros((nx, Gr.shape[1])), Gr])
    return A, G, Cr, info


def stationary_covariance(ss, A, G, intensity: float) -> np.ndarray:
    ev = np.linalg.eigvals(ss.A)
    if np.max(ev.real) >= -1e-9 * np.max(np.abs(ev)):
        raise AnalysisError("the linearised model is not asymptotically stable (an undamped or unstable mode: "
                            f"max Re(lambda) = {np.max(ev.real):.3g} 1/s); a stationary RMS needs damping")
    Q = intensity * np.eye(G.shape[1])
    P = scipy.linalg.solve_continuous_lyapunov(A, -G @ Q @ G.T)
    return (P + P.T) / 2


def optimal_damping(model, output: str, intensity: float = 1.0, parameter: str = "c",
                    bounds: tuple = (1.0, 1e5), values: dict | None = None, **kwargs) -> dict:
    """The value of ``parameter`` minimising the RMS of ``output`` (bounded scalar search).

    Returns ``{"value", "rms", "at_bound"}``; ``at_bound`` when the RMS falls monotonically
    towards a bound (suspension travel always does with more damping).
    """
    vals = dict(model.values)
    vals.update(values or {})
    if parameter not in model.dynamics.param_names:
        raise AnalysisError(f"model '{model.name}' has no parameter '{parameter}'")

    def f(logc):
        v = dict(vals)
        v[parameter] = float(np.exp(logc))
        r = rms_response(model, intensity, v, **kwargs).rms
        if output not in r:
            raise AnalysisError(f"no output '{output}'; outputs: {', '.join(r)}")
        return r[output]

    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    res = scipy.optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    c = float(np.exp(res.x))
    at_bound = abs(res.x - lo) < 1e-3 or abs(res.x - hi) < 1e-3
    return {"value": c, "rms": float(res.fun), "at_bound": bool(at_bound)}


@dataclass(frozen=True)
class FrequencyResponse:
    """``H[f, i, j]``: output ``i`` per unit road displacement of input ``j`` at ``freq_hz[f]``."""

    model: str
    freq_hz: np.ndarray
    H: np.ndarray
    output_names: tuple
    output_units: tuple
    input_names: tuple

    def plot(self, path=None):
        from damper_casadi.analysis.plots import plot_bode

        return plot_bode(self, path)


def frequency_response(model, values: dict | None = None, outputs: tuple | None = None,
                       freq_hz: np.ndarray | None = None) -> FrequencyResponse:
    """Frequency response of the response outputs (tyre loads, body accelerations by default)
    to each road input's displacement."""
    from damper_casadi.analysis.linear import state_space

    vals = dict(model.values)
    vals.update(values or {})
    ss = state_space(model, vals)
    out = response_outputs(model, ss, vals)
    if outputs is None:
        outputs = tuple(n for n in out.names if n.endswith("dynamic_load") or n.startswith("body"))
    idx = []
    for o in outputs:
        if o not in out.names:
            raise AnalysisError(f"no output '{o}'; outputs: {', '.join(out.names)}")
        idx.append(out.names.index(o))
    f = np.logspace(-1, 2, 400) if freq_hz is None else np.asarray(freq_hz, float)
    ridx = [ss.input_index(r) for r in out.road_inputs]
    Br = ss.B[:, ridx]
    C, D = out.C[idx], out.D[idx]
    nx = ss.A.shape[0]
    H = np.empty((len(f), len(idx), len(ridx)), dtype=complex)
    for k, fk in enumerate(f):
        X = np.linalg.solve(2j * np.pi * fk * np.eye(nx) - ss.A, Br)
        H[k] = C @ X + D
    return FrequencyResponse(model.name, f, H, tuple(outputs), tuple(out.units[i] for i in idx), out.road_inputs)
