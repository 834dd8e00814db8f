"""Test data the project owns: generated, deterministic stand-ins for files whose licences
keep them out of this MIT tree (the TUMFTM circuits are LGPL-3.0, the OpenLAP Portaria log
is GPL-3.0). Each generator writes a file in the real format, so the readers are tested on
the format; the numbers the tests check come from how the file was made, not from the
original data.

The MIT-licensed Formula Student maps (AMZ fssim) are copied unchanged into
``tests/data/tracks/amz_fssim/`` with their licence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
FSSIM = DATA / "tracks" / "amz_fssim"


#: the circuit's corners: (x, y) [m] of each polygon vertex and the fillet radius [m]
CIRCUIT_CORNERS = (
    ((0.0, 0.0), 25.0),
    ((900.0, 0.0), 40.0),
    ((1000.0, 250.0), 15.0),
    ((700.0, 330.0), 60.0),
    ((600.0, 600.0), 20.0),
    ((250.0, 520.0), 90.0),
    ((-100.0, 640.0), 30.0),
    ((-220.0, 300.0), 18.0),
)


def circuit_centreline(scale: float = 1.0, spacing: float = 5.0):
    """A closed circuit of straights joined by circular arcs: the polygon
    :data:`CIRCUIT_CORNERS` (times ``scale``) with each corner filleted at its radius
    (hairpins of 15-30 m, fast bends of 60-90 m), about 3.6 km at scale 1, centreline
    points every ``spacing`` metres."""
    P = np.array([c for c, _ in CIRCUIT_CORNERS]) * scale
    R = np.array([r for _, r in CIRCUIT_CORNERS]) * scale
    n = len(P)
    pts = []
    for i in range(n):
        a, b, c = P[i - 1], P[i], P[(i + 1) % n]
        d1 = (b - a) / np.linalg.norm(b - a)
        d2 = (c - b) / np.linalg.norm(c - b)
        turn = np.arctan2(d1[0] * d2[1] - d1[1] * d2[0], d1 @ d2)  # signed turning angle
        t = R[i] * np.tan(abs(turn) / 2)
        p0 = b - t * d1  # arc start; its centre is R to the left (or right) of d1
        normal = np.array([-d1[1], d1[0]]) * np.sign(turn)
        centre = p0 + R[i] * normal
        phi0 = np.arctan2(p0[1] - centre[1], p0[0] - centre[0])
        m = max(int(np.ceil(R[i] * abs(turn) / spacing)), 2)
        phi = phi0 + np.sign(turn) * np.linspace(0.0, abs(turn), m + 1)
        arc = centre + R[i] * np.column_stack([np.cos(phi), np.sin(phi)])
        if pts:  # the straight from the previous arc's end to this arc's start
            q = pts[-1][-1]
            k = max(int(np.ceil(np.linalg.norm(p0 - q) / spacing)), 1)
            pts.append(q + np.outer(np.linspace(0, 1, k + 1)[1:-1], p0 - q))
        pts.append(arc)
    q, p0 = pts[-1][-1], pts[0][0]
    k = max(int(np.ceil(np.linalg.norm(p0 - q) / spacing)), 1)
    pts.append(q + np.outer(np.linspace(0, 1, k + 1)[1:-1], p0 - q))
    xy = np.vstack(pts)
    return xy[:, 0], xy[:, 1]


def write_tumftm_csv(path: Path, scale: float = 1.0) -> Path:
    """A circuit in the TUMFTM racetrack-database format
    (``# x_m,y_m,w_tr_right_m,w_tr_left_m``), a constant 6 m either side."""
    x, y = circuit_centreline(scale)
    lines = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"]
    lines += [f"{a:.6f},{b:.6f},6.000,6.000" for a, b in zip(x, y)]
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass(frozen=True)
class OpenTrackLog:
    """A generated OpenTRACK 'logged data' export and the truth it was made from."""

    path: Path
    samples: int
    true_rate_hz: float  # the rate the rows were really sampled at
    header_rate_hz: float  # what the header claims (deliberately wrong, as in real exports)
    distance_m: float  # the last Distance value, as written (1 m resolution)
    t: np.ndarray  # true sample times [s]
    speed: np.ndarray  # [m/s]
    ax: np.ndarray  # true longitudinal acceleration [m/s^2]
    ay: np.ndarray  # logged lateral acceleration [m/s^2]: the true one plus sensor noise
    ay_noise_g: float  # standard deviation of that noise [g]


def write_opentrack_log(path: Path, true_rate_hz: float = 10.0, header_rate_hz: float = 20.0) -> OpenTrackLog:
    """A hill-climb style run from a standing start, sampled at ``true_rate_hz`` and
    written in OpenTRACK's export format (Distance in km to 1 m, Speed in km/h to 0.01,
    Yaw Velocity in deg/s, Lateral Acceleration in G; a header whose Export Frequency
    says ``header_rate_hz``). The speed is a smooth profile with a known acceleration (a
    launch peaking at 0.64 g, then speeds between 14 and 30 m/s with decelerations up to
    0.19 g) and bends of up to 0.86 g between them.
    """
    g = 9.80665
    dt = 1.0 / true_rate_hz
    t = np.arange(0.0, 110.0 + dt / 2, dt)
    # speed profile [m/s]: launch, then cruising speed modulated between 14 and 30 m/s
    v_cruise = 22.0 + 8.0 * np.sin(2 * np.pi * t / 27.0) * np.tanh(t / 15.0)
    launch = 1.0 - np.exp(-((t / 3.2) ** 2))
    speed = v_cruise * launch
    ax = np.gradient(speed, t)
    # curvature [1/m]: bends whose sign alternates; lateral acceleration v^2 kappa (<= 1.4 g)
    kappa = 0.012 * np.sin(2 * np.pi * t / 11.0) * np.cos(2 * np.pi * t / 37.0)
    ay = speed**2 * kappa
    ay = 1.4 * g * np.tanh(ay / (1.4 * g))
    yaw = np.where(speed > 0.1, ay / np.maximum(speed, 0.1), 0.0)  # rad/s, noise-free
    noise_g = 0.02
    ay = ay + noise_g * g * np.random.default_rng(8608).standard_normal(t.size)  # the accelerometer's noise
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)])
    header = [
        "Format,OpenTRACK,,,,,,",
        "Name,Synthetic Hillclimb,,,,,,",
        "Country,Nowhere,,,,,,",
        "City,Testville,,,,,,",
        "Type,Hillclimb,,,,,,",
        "Config,Open,,,,,,",
        "Direction,Forward,,,,,,",
        "Mirror,On,,,,,,",
        f"Export Frequency,{header_rate_hz:g},Hz,,,,,",
        ",,,,,,,",
        "Distance,Speed,Yaw Velocity,Lateral Acceleration,Elevation,Banking,Grip Factor,Sector",
        "km,km/h,deg/s,G,m,deg,,",
        ",,,,,,,",
    ]
    rows = []
    for i in range(t.size):
        d_km = round(dist[i]) / 1000.0
        rows.append(
            f"{d_km:.3f},{speed[i] * 3.6:.2f},{np.degrees(yaw[i]):.5f},{ay[i] / g:.5f},"
            f"{400 + 0.05 * dist[i]:.1f},0,1,{1 + int(3 * i / t.size)}"
        )
    path.write_text("\n".join(header + rows) + "\n")
    return OpenTrackLog(path, t.size, true_rate_hz, header_rate_hz, round(dist[-1]), t, speed, ax, ay, noise_g)


#: a Magic Formula 5.2 .tir file written for the tests: its lateral peak is
#: (PDY1 + PDY2 dfz) Fz + Fz (PVY1 + PVY2 dfz), dfz = (Fz - FNOMIN) / FNOMIN
TIR = """[MDI_HEADER]
FILE_TYPE = 'tir'
$ a tyre written for this test
[VERTICAL]
FNOMIN = 1000 $ N
[SCALING_COEFFICIENTS]
LFZO = 1
LMUY = 1
[LATERAL_COEFFICIENTS]
PDY1 = 1.5
PDY2 = -0.1
PVY1 = 0.01
PVY2 = 0.0
"""


# --- a quarter car on a sine road: closed forms to check fits against --------------------------

AMPLITUDE = 0.005  # m, the sine road's
FREQ = 4.0  # Hz, inside Wk's most sensitive band


def body_acceleration_per_road(model, f):
    """The quarter car's body acceleration per unit road height at ``f`` [Hz], by hand:
    ``s^2 kt (c s + k) / ((m1 s^2 + c s + k)(m2 s^2 + c s + k + kt) - (c s + k)^2)``."""
    import math

    v = model.values
    s = 2j * math.pi * f
    ks = v["c"] * s + v["k1"]
    den = (v["m1"] * s**2 + ks) * (v["m2"] * s**2 + ks + v["k2"]) - ks**2
    return s**2 * v["k2"] * ks / den


def sine_problem(model, terms, integrator="radau2", dt=0.002, duration=8.0, settle=5.0, **kw):
    """The quarter car's damper ``c`` free on a straight over a sine road (``AMPLITUDE`` m at
    ``FREQ`` Hz under its one wheel), ``terms`` its objective, single shooting."""
    import math

    from damper_casadi.fit.objectives import Objective
    from damper_casadi.fit.problem import FitProblem, FreeParameter
    from damper_casadi.fit.problem_file import straight_lap
    from damper_casadi.inputs.roads import WheelRoads

    lap = straight_lap(10.0, duration, dt)
    t = np.asarray(lap.t)
    roads = WheelRoads(t, {"lf": AMPLITUDE * np.sin(2 * math.pi * FREQ * t)}, "a sine road")
    return FitProblem("sine", model, (FreeParameter("c", 200.0, 5000.0),), lap, roads, inputs={"y": "road.lf"},
                      objective_terms=Objective(tuple(terms)), integrator=integrator, settle=settle,
                      transcription="single_shooting", **kw)


# --- a batch task that takes its time (the worker processes' progress lines) ---------------------


@dataclass(frozen=True)
class SlowTask:
    """A task of :func:`slow_row`: its key, label and how long it takes [s]."""

    key: str
    label: str
    seconds: float


def slow_row(task: SlowTask) -> dict:
    """A worker's row after ``task.seconds`` (picklable: the spawned workers import this module);
    a task labelled "die" ends its worker process instead."""
    import os
    import time

    if task.label == "die":  # the worker process dies with its task
        os._exit(3)
    time.sleep(task.seconds)
    return {"key": task.key, "status": "done", "pid": os.getpid()}
