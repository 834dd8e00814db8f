"""Lap simulation of a point mass on a track's centreline.

The centreline is fitted with a smoothing periodic spline and sampled every ``ds``
metres; its curvature caps the cornering speed at the lateral grip. A forward pass
accelerates as hard as traction, power and the friction ellipse allow, a backward pass
brakes as hard as the brakes and the ellipse allow, and the lap takes the lower speed
of the two at every point. Each step solves the combined-grip condition *at the faster
end of the step* (with drag at the speed that needs the most tyre force), so every step,
and every sample of the resulting lap, stays inside the friction ellipse::

    (a_tyre / ax_max)^2 + (ay / ay_max)^2 <= 1,    a_tyre = ax + drag/m

with ``ax_max`` the traction limit when accelerating and the braking limit when braking.
A closed track is solved as three laps back to back and the middle one kept, so the lap
is periodic (a flying lap); an open track (an acceleration run) starts from rest. Downforce
(``CarLimits.cla_m2``) scales every limit with the tyres' load ``1 + 0.5 rho ClA v^2/(m g)``;
each step takes the grip of its slower end.

That quasi-steady profile steps the accelerations from node to node. Under a jerk limit
(``CarLimits.max_jerk``, the default) it is the start of the minimum-time lap that keeps the
jerk limit with all the others (:mod:`damper_casadi.inputs.lapjerk`), so the lap's ``a_y`` is
``v^2 kappa`` on its path and its speed integrates its ``a_x``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.inputs.lap import G0, Lap
from damper_casadi.inputs.tracks import Track

#: the default jerk limit [m/s^3] of a simulated lap's accelerations: the largest rate of change
#: of either acceleration in a real logged run (OpenLAP's Portaria hill climb log, on the time
#: base its importer finds, 9.7 Hz; 1,108 samples while moving): longitudinal (the smoothed
#: derivative of speed) at most 25.3, lateral at most 19.1 m/s^3, their 99th percentiles 17.1 and
#: 15.9. A 10 Hz log averages jerk over 0.1 s and understates its peaks, so the limit is the
#: largest seen, not a percentile. A quasi-steady lap otherwise steps a_x by up to 5.4 m/s^2
#: within one 5 ms sample (1,090 m/s^3), a load step no tyre (its relaxation) or driver (the
#: pedal) makes, and the damper fit then tunes for it
DEFAULT_MAX_JERK = 25.0


@dataclass(frozen=True)
class CarLimits:
    """Performance envelope of the car for the lap simulation (FSAE defaults).

    Parameters
    ----------
    mass : float
        Car and driver [kg]; 295 kg is the thesis's 650 lb (Table 4.1).
    ay_max_g : float
        Lateral grip [g]; the 2007 UNM car reached about 1.5 g (thesis section 4.5.1).
    ax_traction_g : float
        Longitudinal traction limit when accelerating [g] (rear-wheel drive).
    ax_brake_g : float
        Braking limit [g].
    power_w : float
        Power at the wheels [W] (a restricted 600 cc FSAE engine).
    cda_m2 : float
        Drag area [m^2] (no aerodynamic package, as the thesis's car).
    cla_m2 : float
        Downforce area ``ClA`` [m^2] (lift coefficient times area, positive down; 0: no wings,
        negative: lift). The downforce ``0.5 rho ClA v^2`` loads the tyres, so every grip limit
        (lateral, traction, braking) scales with the load ``1 + downforce/(m g)`` (a constant
        friction coefficient).
    rho : float
        Air density [kg/m^3].
    v_max : float
        Top speed [m/s] (gearing or rev limit).
    max_jerk : float or None
        The lap's a_y and its tyres' a_x (a_x plus the drag) change by at most this rate
        [m/s^3], inside the friction ellipse (the tyres' relaxation and the driver's hands and
        feet; :data:`DEFAULT_MAX_JERK`, from a logged run), in the minimum-time speed solution
        (:mod:`damper_casadi.inputs.lapjerk`), so the lap's a_y stays ``v^2 kappa`` and its speed
        integrates its a_x; None: the quasi-steady profile (every limit but the jerk, node by node).
    """

    mass: float = 295.0
    ay_max_g: float = 1.5
    ax_traction_g: float = 1.0
    ax_brake_g: float = 1.5
    power_w: float = 50_000.0
    cda_m2: float = 1.0
    cla_m2: float = 0.0
    rho: float = 1.2
    v_max: float = 30.0
    max_jerk: float | None = DEFAULT_MAX_JERK

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if k == "max_jerk" and v is None:
                continue
            if k == "cla_m2":  # downforce (positive), none, or lift (negative)
                if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
                    raise InputDataError(f"car limit cla_m2 = {v!r} must be a finite area [m^2] (positive: "
                                         f"downforce, negative: lift)")
                continue
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputDataError(f"car limit {k} = {v!r} must be a positive number")

    @property
    def drag_per_mass(self) -> float:
        """``c_d`` with drag acceleration ``c_d * v^2`` [1/m]."""
        return 0.5 * self.rho * self.cda_m2 / self.mass

    @property
    def downforce_per_weight(self) -> float:
        """``c_l`` with the tyres' load ``m g (1 + c_l v^2)`` [s^2/m^2]: the downforce over the weight."""
        return 0.5 * self.rho * self.cla_m2 / (self.mass * G0)

    def load_factor(self, speed) -> np.ndarray:
        """The tyres' load over the car's weight at ``speed`` [m/s]: every grip limit scales with it."""
        return 1.0 + self.downforce_per_weight * np.asarray(speed, dtype=float) ** 2


@dataclass(frozen=True)
class Path:
    """A smoothed centreline sampled every ``ds``: arc length, position, curvature."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    kappa: np.ndarray
    closed: bool
    length: float


def smooth_path(track: Track, ds: float = 0.25, smoothing: float = 0.1) -> Path:
    """Fit a smoothing spline through the centreline and sample it every ``ds`` metres.

    Parameters
    ----------
    smoothing : float
        RMS distance [m] the spline may stay from the centreline points (SciPy's
        ``s = n * smoothing^2``): cone midpoints are noisy at about 0.1 m.
    """
    if not ds > 0:
        raise InputDataError(f"path step ds = {ds} must be positive")
    import scipy.interpolate  # (here: half a second of every process's start where no track is splined)

    x, y = track.x, track.y
    n = x.size
    k = 3 if n > 3 else n - 1
    try:
        tck, _ = scipy.interpolate.splprep([x, y], s=n * smoothing**2, per=1 if track.closed else 0, k=k)
    except Exception as e:  # scipy raises several types for degenerate input
        raise InputDataError(f"track '{track.name}': cannot fit a centreline spline ({e})") from None
    uu = np.linspace(0.0, 1.0, 20 * n + 1)
    xs, ys = scipy.interpolate.splev(uu, tck)
    seg = np.hypot(np.diff(xs), np.diff(ys))
    sd = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(sd[-1])
    m = max(int(round(length / ds)), 8)
    s = np.linspace(0.0, length, m + 1)
    u = np.interp(s, sd, uu)
    if track.closed:
        s, u = s[:-1], u[:-1]
    px, py = scipy.interpolate.splev(u, tck)
    dx, dy = scipy.interpolate.splev(u, tck, der=1)
    ddx, ddy = scipy.interpolate.splev(u, tck, der=2)
    kappa = (dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-300)
    return Path(s=s, x=np.asarray(px), y=np.asarray(py), kappa=np.asarray(kappa), closed=track.closed, length=length)


def _max_feasible(alpha: float, beta: float, k: float, ay: float, axt: float, axb: float,
                  cl: float = 0.0, load: float = 1.0, cap: float = math.inf) -> float | None:
    """The largest ``u >= 0`` whose tyre acceleration ``f = alpha*u + beta`` and lateral
    acceleration ``u*k`` lie inside the friction ellipse (traction limit ``axt`` where ``f >= 0``,
    braking limit ``axb`` where ``f < 0``) at the load ``load * (1 + cl*u)`` [weights]: every limit
    scales with it; ``u <= cap``. None when no ``u`` is feasible, ``inf`` when downforce makes
    every larger ``u`` feasible.

    The ellipse ``(f/(L g_u))^2 + (u k/(ay g_u))^2 <= 1``, ``g_u = load (1 + cl u)``, is the
    quadratic ``q(u) = (f/L)^2 + (u k/ay)^2 - load^2 (1 + cl u)^2 <= 0``, with ``1 + cl u > 0``
    (under lift, a load left)."""
    best = None
    u_star = -beta / alpha  # where f changes sign
    for lim, want_pos in ((axt, True), (axb, False)):
        qa = alpha * alpha / lim**2 + k * k / ay**2 - (load * cl) ** 2
        qb = 2 * alpha * beta / lim**2 - 2 * cl * load**2
        qc = beta * beta / lim**2 - load**2
        lo, hi = 0.0, cap
        if (alpha > 0) == want_pos:  # the half-line where f has the wanted sign
            lo = max(lo, u_star)
        else:
            hi = min(hi, u_star)
        if cl < 0:
            hi = min(hi, -1.0 / cl)
        u = _largest_feasible(qa, qb, qc, lo, hi)
        if u is not None and (best is None or u > best):
            best = u
    return best


def _largest_feasible(qa: float, qb: float, qc: float, lo: float, hi: float) -> float | None:
    """The largest ``u`` in ``[lo, hi]`` (``hi`` may be infinite) with ``qa u^2 + qb u + qc <= 0``."""
    if hi < lo:
        return None
    if math.isinf(hi):
        if qa < 0 or (qa == 0 and (qb < 0 or (qb == 0 and qc <= 0))):
            return math.inf
    elif (qa * hi + qb) * hi + qc <= 0:
        return hi
    if qa == 0:
        roots = [-qc / qb] if qb != 0 else []
    else:
        disc = qb * qb - 4 * qa * qc
        if disc < 0:
            return None
        r = math.sqrt(disc)
        roots = [(-qb - r) / (2 * qa), (-qb + r) / (2 * qa)]
    # a root a rounding error past an end is that end (a steady corner's step ends at its start)
    tol = 1e-12 * max(1.0, abs(lo), abs(hi) if math.isfinite(hi) else abs(lo))
    inside = [min(max(r, lo), hi) for r in roots if lo - tol <= r <= hi + tol]
    return max(inside) if inside else None


def speed_profile(kappa: np.ndarray, ds: float, car: CarLimits, v_start: float | None, v_end: float | None):
    """Node speeds [m/s] along ``len(kappa)`` nodes ``ds`` apart.

    Each step is checked against the larger |curvature| of its two end nodes, so the
    lateral acceleration at both ends is covered, with drag at the step's faster end
    when accelerating and at its slower end when braking (the more demanding choice).
    ``v_start``/``v_end``: speed fixed at the first/last node (None: free).
    """
    kn = np.abs(np.asarray(kappa, dtype=float))
    m = kn.size - 1
    k_step = np.maximum(kn[1:], kn[:-1])
    ay = car.ay_max_g * G0
    axt = car.ax_traction_g * G0
    axb = car.ax_brake_g * G0
    cd = car.drag_per_mass
    cl = car.downforce_per_weight
    # steady cornering: drag must be overcome too, (cd u/axt)^2 + (u k/ay)^2 <= (1 + cl u)^2, so
    # u <= 1/(sqrt(Q) - cl) where the grip grows slower than the demand (else only v_max caps it)
    root_q = np.sqrt((cd / axt) ** 2 + (kn / ay) ** 2)
    with np.errstate(divide="ignore"):
        u_corner = np.where(root_q > cl, 1.0 / np.maximum(root_q - cl, 1e-300), np.inf)
    u_corner = np.minimum(u_corner, car.v_max**2)

    # forward: u1 = v_{i+1}^2 from u0; f = (u1 - u0)/(2 ds) + cd*u1, power limit at v_i
    fwd = np.empty(m + 1)
    fwd[0] = u_corner[0] if v_start is None else min(v_start**2, u_corner[0])
    A = 1.0 / (2 * ds) + cd
    for i in range(m):
        u0 = fwd[i]
        B = -u0 / (2 * ds)
        u1 = _step_feasible(A, B, k_step[i], ay, axt, axb, cl, u0)
        if u1 is None:  # too fast to make the next node: the backward pass brakes for it
            u1 = min(u0, u_corner[i + 1])
        if u0 > 0:
            u1 = min(u1, (car.power_w / (car.mass * math.sqrt(u0)) - B) / A)
        fwd[i + 1] = max(min(u1, u_corner[i + 1]), 0.0)

    # backward: u0 = v_i^2 from u1; f = (u1 - u0)/(2 ds) + cd*u1
    bwd = np.empty(m + 1)
    bwd[m] = u_corner[m] if v_end is None else min(v_end**2, u_corner[m])
    alpha = -1.0 / (2 * ds)
    for i in range(m - 1, -1, -1):
        u1 = bwd[i + 1]
        u0 = _step_feasible(alpha, u1 / (2 * ds) + cd * u1, k_step[i], ay, axt, axb, cl, u1)
        bwd[i] = max(min(u1 if u0 is None else u0, u_corner[i]), 0.0)
    return np.sqrt(np.minimum(fwd, bwd))


def _step_feasible(alpha: float, beta: float, k: float, ay: float, axt: float, axb: float, cl: float,
                   u_known: float) -> float | None:
    """:func:`_max_feasible` for a step whose other end runs at ``u_known``, the grip that of the
    slower end (the less of the two under downforce, so both nodes stay inside their ellipses):
    the known end's where the unknown one is faster, its own where it is slower."""
    if cl == 0:
        return _max_feasible(alpha, beta, k, ay, axt, axb)
    faster = _max_feasible(alpha, beta, k, ay, axt, axb, 0.0, 1.0 + cl * u_known) if cl > 0 else None
    if faster is not None and faster >= u_known:
        return faster
    if cl > 0:
        return _max_feasible(alpha, beta, k, ay, axt, axb, cl, 1.0, cap=u_known)
    # lift: the faster end has the less grip; above u_known the unknown end's, below the known's
    above = _max_feasible(alpha, beta, k, ay, axt, axb, cl, 1.0)
    if above is not None and above >= u_known:
        return above
    return _max_feasible(alpha, beta, k, ay, axt, axb, 0.0, 1.0 + cl * u_known, cap=u_known)


@dataclass(frozen=True)
class LapSimResult:
    """A simulated lap: the Lap (time series) and the per-node solution of one lap."""

    lap: Lap
    lap_time: float
    laps: int
    s: np.ndarray
    v: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    ax_tyre: np.ndarray
    kappa: np.ndarray
    car: CarLimits

    def ellipse_usage(self) -> np.ndarray:
        """``(a_tyre/ax_max)^2 + (ay/ay_max)^2`` at every node, the limits at the node's load
        (<= 1 by construction)."""
        return ellipse_usage(self.car, self.v, self.ax_tyre, self.ay)


def ellipse_usage(car: CarLimits, speed, ax_tyre, ay) -> np.ndarray:
    """``(a_tyre/ax_max)^2 + (ay/ay_max)^2`` of ``car`` at each sample: the tyres' acceleration
    ``ax_tyre`` (a_x with the drag) and ``ay`` [m/s^2] against the limits at the load of ``speed``."""
    ax_tyre = np.asarray(ax_tyre, dtype=float)
    load = car.load_factor(speed)
    lim = np.where(ax_tyre >= 0, car.ax_traction_g, car.ax_brake_g) * G0 * load
    return (ax_tyre / lim) ** 2 + (np.asarray(ay, dtype=float) / (car.ay_max_g * G0 * load)) ** 2


def simulate_lap(
    track: Track,
    car: CarLimits | None = None,
    laps: int = 1,
    dt: float = 0.005,
    ds: float = 0.25,
    smoothing: float = 0.1,
) -> LapSimResult:
    """Simulate ``laps`` flying laps of a closed track (or one run of an open track).

    Parameters
    ----------
    track : Track
    car : CarLimits
    laps : int
        Laps back to back (closed tracks only).
    dt : float
        Time step of the returned :class:`Lap` [s].
    ds : float
        Path step [m].
    smoothing : float
        Centreline smoothing [m], see :func:`smooth_path`.
    """
    car = car or CarLimits()
    _check_lapsim_args(track, laps, dt, ds, smoothing)
    path = smooth_path(track, ds=ds, smoothing=smoothing)
    s, v, ax, ay, kap, xs, ys = _one_lap(track, path, car)
    ax_tyre = ax + car.drag_per_mass * v * v
    t_seg = 2 * (path.length / (path.s.size if path.closed else path.s.size - 1)) / np.maximum(v[1:] + v[:-1], 1e-12)
    t = np.concatenate([[0.0], np.cumsum(t_seg)])
    lap_time = float(t[-1])
    lap = _lap_on_grid(track, path, car, laps, dt, t, s, {"v": v, "ax": ax, "ay": ay, "k": kap, "x": xs, "y": ys},
                       lap_time)
    return LapSimResult(lap, lap_time, laps, s, v, ax, ay, ax_tyre, kap, car)


def _check_lapsim_args(track: Track, laps: int, dt: float, ds: float, smoothing: float) -> None:
    """Refuse a step, path step, smoothing or lap count that is not one (an open track runs once)."""
    for name, v in (("dt", dt), ("ds", ds)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InputDataError(f"lap simulation: {name} = {v!r} must be a positive number of "
                                 f"{'seconds' if name == 'dt' else 'metres'}")
    if not (isinstance(smoothing, (int, float)) and math.isfinite(smoothing) and smoothing >= 0):
        raise InputDataError(f"lap simulation: smoothing = {smoothing!r} must be a length >= 0 [m]")
    if not (isinstance(laps, int) and laps >= 1):
        raise InputDataError(f"laps = {laps!r} must be a positive integer")
    if not track.closed and laps != 1:
        raise InputDataError(f"track '{track.name}' is open (not a circuit): only laps = 1 is possible")


def _one_lap(track: Track, path, car: CarLimits):
    """One lap's speed profile on the path's nodes: ``(s, v, ax, ay, curvature, x, y)``, a closed
    track's with its first node repeated at the end. The quasi-steady profile (a closed track's
    middle lap of three, so that it starts at its own flying speed), or, under a jerk limit, the
    minimum-time lap it starts (:func:`~damper_casadi.inputs.lapjerk.jerk_limited_profile`)."""
    dss = path.length / (path.s.size if path.closed else path.s.size - 1)
    if path.closed:
        m = path.s.size
        kap = np.append(path.kappa, path.kappa[0])
        v3 = speed_profile(np.concatenate([path.kappa] * 3 + [path.kappa[:1]]), dss, car, v_start=0.0, v_end=0.0)
        v = v3[m : 2 * m + 1]  # the middle lap, m + 1 nodes (last = first of the next lap)
        xs, ys = np.append(path.x, path.x[0]), np.append(path.y, path.y[0])
        s = np.append(path.s, path.length)
    else:
        kap, xs, ys, s = path.kappa, path.x, path.y, path.s
        v = speed_profile(kap, dss, car, v_start=0.0, v_end=None)
    if np.any(v[1:-1] <= 0) or v.max() <= 0:
        raise InputDataError(f"track '{track.name}': the car cannot move (check the car limits)")
    u = v * v
    ax_seg = np.diff(u) / (2 * dss)
    ax = np.empty_like(v)
    ax[1:-1] = 0.5 * (ax_seg[1:] + ax_seg[:-1])
    if path.closed:
        ax[0] = ax[-1] = 0.5 * (ax_seg[0] + ax_seg[-1])
    else:
        ax[0], ax[-1] = ax_seg[0], ax_seg[-1]
    if car.max_jerk is not None:
        nodes = slice(0, -1) if path.closed else slice(None)
        vj, aj = _jerk_limited(kap[nodes], dss, car, path.closed, v[nodes], ax[nodes], track.name)
        v, ax = (np.append(vj, vj[0]), np.append(aj, aj[0])) if path.closed else (vj, aj)
        u = v * v
    return s, v, ax, u * kap, kap, xs, ys


_JERK_CACHE: dict = {}

#: the solved laps' file format in the cache (a change of the NLP makes a new one)
_JERK_FORMAT = "lapjerk-1"


def _jerk_limited(kappa, ds, car, closed, v, ax, name):
    """:func:`~damper_casadi.inputs.lapjerk.jerk_limited_profile`, kept for this process and in
    the user cache's ``laps/`` (the default lap is made at several steps and in every worker
    process; its profile depends on the path and the car only). A cache file that cannot be
    read is solved again."""
    import hashlib

    from damper_casadi.inputs.lapjerk import jerk_limited_profile

    h = hashlib.sha256(np.ascontiguousarray(kappa, dtype=float).tobytes())
    h.update(repr((_JERK_FORMAT, float(ds), sorted(asdict(car).items()), bool(closed))).encode())
    key = h.hexdigest()
    if key not in _JERK_CACHE:
        if len(_JERK_CACHE) >= 16:
            _JERK_CACHE.pop(next(iter(_JERK_CACHE)))
        _JERK_CACHE[key] = _cached_profile(key, kappa.size) or \
            _store_profile(key, jerk_limited_profile(kappa, ds, car, closed, v, ax, name))
    vj, aj = _JERK_CACHE[key]
    return vj.copy(), aj.copy()


def _cached_profile(key: str, n: int):
    """The cached ``(v, a)`` of ``key`` (None: not there, or not readable as ``n`` nodes)."""
    from damper_casadi.cachedir import cache_base

    path = cache_base() / "laps" / f"{key}.npz"
    try:
        with np.load(path) as f:
            v, a = np.array(f["v"]), np.array(f["a"])
    except (OSError, KeyError, ValueError):
        return None
    return (v, a) if v.shape == a.shape == (n,) and np.all(np.isfinite(v)) and np.all(np.isfinite(a)) else None


def _store_profile(key: str, profile):
    """Write ``(v, a)`` to the cache (atomically; a cache that cannot be written is skipped)."""
    import os
    import tempfile

    from damper_casadi.cachedir import cache_base

    d = cache_base() / "laps"
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".npz.tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, v=profile[0], a=profile[1])
        os.replace(tmp, d / f"{key}.npz")
    except OSError:
        pass
    return profile


def _lap_on_grid(track: Track, path, car: CarLimits, laps: int, dt: float, t, s, chan: dict, lap_time: float) -> Lap:
    """The laps back to back on a uniform grid of ``dt`` (its size checked before anything is
    built), every channel linear in time between the path's nodes (so a jerk-limited lap's
    samples keep its limit)."""
    from damper_casadi.inputs.lap import grid_samples

    grid_samples(laps * lap_time, dt, f"track '{track.name}', {laps} laps")
    if laps > 1:
        tt = np.concatenate([t[:-1] + i * lap_time for i in range(laps)] + [[laps * lap_time]])
        ss = np.concatenate([s[:-1] + i * path.length for i in range(laps)] + [[laps * path.length]])
        chan = {k: np.concatenate([a[:-1]] * laps + [a[-1:]]) for k, a in chan.items()}
    else:
        tt, ss = t, s
    n = int(math.floor(tt[-1] / dt + 1e-9)) + 1
    tg = dt * np.arange(n)

    def on_grid(a):
        return np.interp(tg, tt, a)

    # the tyres' a_x (a_x with the drag) linear between the nodes, as the jerk limit holds it;
    # the lap's a_x is that less the drag at the sample's speed
    speed_g = on_grid(chan["v"])
    drag = car.drag_per_mass * speed_g**2
    tyre_g = on_grid(chan["ax"] + car.drag_per_mass * chan["v"] ** 2)
    ay_g = on_grid(chan["ay"])
    return Lap(
        t=tg,
        ay=ay_g,
        ax=tyre_g - drag,
        az=np.zeros(n),
        speed=speed_g,
        distance=on_grid(ss),
        curvature=on_grid(chan["k"]),
        x=on_grid(chan["x"]),
        y=on_grid(chan["y"]),
        name=f"{track.name} x{laps}" if laps > 1 else track.name,
        source=(f"minimum-time lap simulation (jerk-limited) of {track.source or track.name}" if car.max_jerk
                is not None else f"quasi-steady-state lap simulation of {track.source or track.name}"),
        lap_time=lap_time,
        meta={"car": asdict(car), "track_length_m": path.length, "laps": laps,
              "jerk_limit": (f"a_y and the tyres' a_x change by at most {car.max_jerk:g} m/s^3, a limit of the "
                             f"minimum-time speed solution with the friction ellipse, so a_y = v^2 kappa on the path "
                             f"and the speed integrates a_x (the default, "
                             f"{DEFAULT_MAX_JERK:g} m/s^3, is the largest |da/dt| in a logged run: OpenLAP's "
                             f"Portaria hill climb, on its importer's 9.7 Hz time base)") if car.max_jerk is not None else
              "none: the quasi-steady accelerations as computed"},
    )


#: the default lap length of the method: the thesis's Mid-Ohio lap ran 79.785 s
DEFAULT_DURATION = 80.0


@functools.lru_cache(maxsize=8)
def default_lap(dt: float = 0.005, car: CarLimits | None = None) -> Lap:
    """The built-in lap: back-to-back flying laps of the bundled FSG map, about 80 s (one per
    step and car in a process: a Lap is immutable, and ``run`` asks for it once per stage)."""
    from damper_casadi.inputs.tracks import load_track

    track = load_track("FSG")
    one = simulate_lap(track, car=car, laps=1, dt=dt)
    laps = max(1, int(round(DEFAULT_DURATION / one.lap_time)))
    return simulate_lap(track, car=car, laps=laps, dt=dt).lap
