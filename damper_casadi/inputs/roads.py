"""Road inputs: ISO 8608 random profiles, the thesis's uniform noise, and wheel time series.

ISO 8608 gives the displacement PSD ``Gd(n) = Gd(n0) (n/n0)^-w`` [m^3] over spatial
frequency ``n`` [cycles/m], ``n0 = 0.1``; classes A-H by their geometric means (from the
bundled Project Chrono table, BSD-3-Clause). A profile is synthesised by FFT with
deterministic amplitudes ``sqrt(2 Gd(n_k) dn)`` and random phases, periodic over its
length (a closed track sees the same road every lap), seeded and reproducible.

Left and right tracks are correlated with the coherence of the same table,
``xi(Omega) = (1 + (Omega B^a / omega_p)^w)^-p`` (``Omega = 2 pi n`` [rad/m], ``B`` the track
width): each right Fourier coefficient is ``xi c_left + sqrt(1 - xi^2) c_new``, which keeps
the right track's PSD and gives a coherence function equal to ``xi`` (Chrono blends the
phase angles instead, which defines no coherence; classes F-H are uncorrelated, as there).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.inputs.lap import G0, Lap

N0 = 0.1  # ISO 8608 reference spatial frequency [cycles/m]
INCH = 0.0254
ROAD_CLASSES = tuple("ABCDEFGH")


@functools.lru_cache(maxsize=1)
def iso8608_table() -> dict:
    """The bundled ISO 8608 parameter table (Project Chrono, BSD-3-Clause)."""
    path = resources.files("damper_casadi") / "data" / "road" / "iso8608_chrono_parameters.json"
    return json.loads(path.read_text(encoding="utf-8"))


def class_gd_n0(road_class: str) -> float:
    """Gd(n0) [m^3] of an ISO 8608 class: the class's geometric mean (16e-6 for A ... H)."""
    c = str(road_class).upper()
    if c not in ROAD_CLASSES:
        raise InputDataError(f"ISO 8608 road class {road_class!r} is not one of {', '.join(ROAD_CLASSES)}")
    return float(iso8608_table()["iso_classes_geometric_mean"][c]["Gd_n0_m3_iso_rounded"])


def class_coherence(road_class: str) -> dict | None:
    """Coherence parameters ``omega_p``, ``p``, ``a`` of a class (None: uncorrelated)."""
    return iso8608_table()["left_right_coherence"]["per_class_omega_p_p_a"].get(str(road_class).upper())


def coherence(n, track_width: float, omega_p: float, p: float, a: float, waviness: float = 2.0):
    """Left/right coherence ``xi`` at spatial frequency ``n`` [cycles/m]."""
    omega = 2 * np.pi * np.asarray(n, dtype=float)
    return (1.0 + (omega * track_width**a / omega_p) ** waviness) ** (-p)


@dataclass(frozen=True)
class RoadProfile:
    """Left and right road heights [m] on a uniform distance grid, periodic over ``length``."""

    length: float
    dx: float
    z_left: np.ndarray
    z_right: np.ndarray
    description: str = ""
    gd_n0: float | None = None
    waviness: float = 2.0
    band: tuple = (0.05, 10.0)

    def height(self, s, side: str = "left") -> np.ndarray:
        """Road height [m] at distances ``s`` [m] (wrapped periodically), linear interpolation."""
        z = {"left": self.z_left, "right": self.z_right}[side]
        s = np.mod(np.asarray(s, dtype=float), self.length)
        grid = self.dx * np.arange(z.size + 1)
        return np.interp(s, grid, np.append(z, z[0]))


def iso8608_profile(
    length: float,
    road_class: str = "C",
    seed: int = 0,
    dx: float = 0.01,
    band: tuple[float, float] = (0.05, 10.0),
    gd_n0: float | None = None,
    waviness: float = 2.0,
    track_width: float | None = None,
    correlated: bool = True,
) -> RoadProfile:
    """A random ISO 8608 road, left and right tracks, periodic over ``length`` [m].

    Parameters
    ----------
    length : float
        Profile length [m] (a track's lap length makes every lap see the same road).
    road_class : str
        ISO 8608 class A-H (class mean); ``gd_n0`` [m^3] overrides it.
    seed : int
        Random seed: the same seed gives the same road.
    dx : float
        Distance step [m].
    band : (float, float)
        Spatial-frequency band [cycles/m]: 0.05-10 by default (wavelengths 0.1-20 m; the
        suspension does not see longer waves and the contact patch filters shorter ones).
    waviness : float
        PSD exponent ``w`` (2 in ISO 8608).
    track_width : float, optional
        For the left/right coherence; None, or ``correlated=False``: independent tracks.
    """
    if not (length > 0 and dx > 0 and dx < length / 4):
        raise InputDataError(f"road profile: need length > 0 and 0 < dx < length/4 (got {length}, {dx})")
    lo, hi = band
    if not (0 < lo < hi):
        raise InputDataError(f"road profile: band {band} must be 0 < low < high [cycles/m]")
    g0 = class_gd_n0(road_class) if gd_n0 is None else float(gd_n0)
    if not g0 > 0:
        raise InputDataError(f"road profile: Gd(n0) must be positive, got {g0}")
    n_pts = int(np.ceil(length / dx))
    n_pts += n_pts % 2
    dx_eff = length / n_pts
    k = np.arange(n_pts // 2 + 1)
    n = k / length
    dn = 1.0 / length
    inband = (n >= lo) & (n <= min(hi, 0.5 / dx_eff)) & (k > 0)
    amp = np.zeros(n.size)
    amp[inband] = np.sqrt(2.0 * g0 * (n[inband] / N0) ** (-waviness) * dn)
    rng = np.random.default_rng(seed)
    c_left = np.exp(1j * rng.uniform(0, 2 * np.pi, n.size))
    c_new = np.exp(1j * rng.uniform(0, 2 * np.pi, n.size))
    xi = np.zeros(n.size)
    coh = class_coherence(road_class) if gd_n0 is None else None
    if correlated and track_width is not None and coh is not None:
        xi = coherence(n, track_width, coh["omega_p"], coh["p"], coh["a"], waviness)
    c_right = xi * c_left + np.sqrt(1.0 - xi**2) * c_new
    zl = np.fft.irfft(amp * c_left * n_pts / 2, n=n_pts)
    zr = np.fft.irfft(amp * c_right * n_pts / 2, n=n_pts)
    desc = f"ISO 8608 class {road_class.upper() if gd_n0 is None else 'custom'}, Gd(n0) = {g0:.3g} m^3, w = {waviness}, " \
           f"band {lo}-{hi} cycles/m, seed {seed}"
    return RoadProfile(length, dx_eff, zl, zr, desc, g0, waviness, (lo, hi))


def psd_estimate(z: np.ndarray, dx: float, segment: float = 50.0):
    """One-sided displacement PSD [m^3] over spatial frequency [cycles/m] (Welch)."""
    import scipy.signal

    nper = int(segment / dx)
    f, p = scipy.signal.welch(z, fs=1.0 / dx, nperseg=nper, detrend="constant")
    return f, p


@dataclass(frozen=True)
class WheelRoads:
    """Road height [m] under each wheel on the lap's time grid, keyed by corner."""

    t: np.ndarray
    heights: dict
    description: str = ""

    def __getitem__(self, corner: str) -> np.ndarray:
        return self.heights[corner]

    def head(self, n: int) -> "WheelRoads":
        """The first ``n`` samples (to go with ``Lap.window`` from the start)."""
        return WheelRoads(self.t[:n], {k: np.asarray(v)[:n] for k, v in self.heights.items()}, self.description)

    def resample(self, t) -> "WheelRoads":
        """The same roads on the time grid ``t`` [s] (linear interpolation): the road of a lap
        resampled to a shorter step (:meth:`Lap.resample`)."""
        t = np.asarray(t, dtype=float)
        return WheelRoads(t, {k: np.interp(t, self.t, np.asarray(v)) for k, v in self.heights.items()},
                          self.description)


def wheel_roads(lap: Lap, profile: RoadProfile, wheelbase: float) -> WheelRoads:
    """Road heights under the four wheels: the front wheels at the distance travelled,
    the rear wheels on the same tracks one wheelbase [m] behind (delayed by
    wheelbase/speed). Keys ``lf, lr, rr, rf`` (and ``l``, ``r`` for two-track models)."""
    s = lap.travelled
    h = {
        "lf": profile.height(s, "left"),
        "rf": profile.height(s, "right"),
        "lr": profile.height(s - wheelbase, "left"),
        "rr": profile.height(s - wheelbase, "right"),
    }
    h["l"], h["r"] = h["lf"], h["rf"]
    return WheelRoads(np.asarray(lap.t), h, profile.description)


def uniform_noise(lap: Lap, amplitude: float = 0.005 * INCH, seed: int = 0) -> WheelRoads:
    """The thesis's road input: independent uniform noise of +/- ``amplitude`` [m] at each
    wheel and sample (0.005 in, sections 4.4.1-4.4.3)."""
    rng = np.random.default_rng(seed)
    h = {c: rng.uniform(-amplitude, amplitude, lap.n) for c in ("lf", "lr", "rr", "rf")}
    h["l"], h["r"] = h["lf"], h["rf"]
    return WheelRoads(np.asarray(lap.t), h, f"uniform noise +/- {amplitude:.4g} m, seed {seed}")


def flat(lap: Lap) -> WheelRoads:
    z = np.zeros(lap.n)
    return WheelRoads(np.asarray(lap.t), {c: z for c in ("lf", "lr", "rr", "rf", "l", "r")}, "flat road")


def slalom_lap(
    duration: float = 20.0,
    omega: float = 4.33,
    amplitude_g: float = 1.6,
    dt: float = 0.005,
    speed: float = 15.0,
) -> Lap:
    """The 2DOF roll model's slalom (thesis section 4.4.1): ``ay = 1.6 g sin(4.33 t)``;
    with the models' roll moment ``m*h*ay`` its amplitude is 1.6 g times weight times CG
    height (13,056 lb*in for the thesis's 680 lb, 12 in car)."""
    if not (duration > 0 and dt > 0 and dt < duration):
        raise InputDataError(f"slalom: need 0 < dt < duration (got dt={dt}, duration={duration})")
    from damper_casadi.inputs.lap import grid_samples

    n = grid_samples(duration, dt, "slalom")
    t = dt * np.arange(n)
    ay = amplitude_g * G0 * np.sin(omega * t)
    z = np.zeros(n)
    return Lap(t=t, ay=ay, ax=z, az=z, speed=np.full(n, speed), name="slalom",
               source=f"thesis section 4.4.1: {amplitude_g} g sin({omega} t)")


def input_matrix(input_names, lap: Lap, roads: WheelRoads | None, mapping=None) -> np.ndarray:
    """The model input matrix (samples x inputs) in ``input_names`` order.

    ``ay``, ``ax``, ``az`` come from the lap; ``road_<corner>`` and ``y`` (the quarter
    car's road) from the wheel roads; ``mapping`` maps any input explicitly (see
    :mod:`damper_casadi.inputs.inputmap`).
    """
    from damper_casadi.inputs import inputmap

    return inputmap.input_matrix(inputmap.resolve_sources(input_names, mapping), lap, roads)
