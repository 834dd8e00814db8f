"""Track maps: centrelines from Formula Student cone maps, TUMFTM CSVs and plain x,y CSVs.

A :class:`Track` is an ordered centreline (x, y) [m], closed (a circuit) or open (an
acceleration run). The bundled ``FSG`` map (AMZ fssim, MIT licence, kept beside it in
``damper_casadi/data/tracks/``) needs no file.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from damper_casadi.errors import InputDataError

BUNDLED_TRACKS = {"FSG": "FSG.yaml"}
#: generated layouts (no file): name -> description
GENERATED_TRACKS = {"skidpad": "Formula Student skidpad figure-eight, centreline radius 9.125 m"}


@dataclass(frozen=True)
class Track:
    """An ordered centreline.

    Parameters
    ----------
    x, y : array
        Centreline points [m], in driving order; a closed track does not repeat its
        first point at the end.
    closed : bool
        A circuit (laps run back to back) or an open run from a standing start.
    name, source : str
    """

    x: np.ndarray
    y: np.ndarray
    closed: bool = True
    name: str = "track"
    source: str = ""

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if x.shape != y.shape or x.ndim != 1:
            raise InputDataError(f"track '{self.name}': x and y must be equal-length vectors")
        if x.size < 4:
            raise InputDataError(f"track '{self.name}': needs at least 4 centreline points, got {x.size}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise InputDataError(f"track '{self.name}': centreline has non-finite points")
        seg = np.hypot(np.diff(x), np.diff(y))
        keep = np.concatenate([[True], seg > 1e-9])
        x, y = x[keep], y[keep]
        if self.closed and np.hypot(x[-1] - x[0], y[-1] - y[0]) < 1e-9:
            x, y = x[:-1], y[:-1]
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)

    @property
    def length(self) -> float:
        """Polyline length [m] (closing segment included for a closed track)."""
        x, y = (np.append(self.x, self.x[0]), np.append(self.y, self.y[0])) if self.closed else (self.x, self.y)
        return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


def _closest_on_polyline(px, py, qx, qy):
    """For each point p, the closest point on the polyline q (vectorised over segments)."""
    ax, ay = qx[:-1], qy[:-1]
    bx, by = qx[1:], qy[1:]
    dx, dy = bx - ax, by - ay
    L2 = np.maximum(dx * dx + dy * dy, 1e-18)
    t = ((px[:, None] - ax) * dx + (py[:, None] - ay) * dy) / L2
    t = np.clip(t, 0.0, 1.0)
    cx = ax + t * dx
    cy = ay + t * dy
    d2 = (px[:, None] - cx) ** 2 + (py[:, None] - cy) ** 2
    j = np.argmin(d2, axis=1)
    rows = np.arange(px.size)
    return cx[rows, j], cy[rows, j]


def _resample_polyline(x, y, spacing):
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    n = max(int(np.ceil(s[-1] / spacing)), 4)
    si = np.linspace(0.0, s[-1], n + 1)
    return np.interp(si, s, x), np.interp(si, s, y)


def centreline_from_cones(left, right, name: str, source: str, spacing: float = 0.5) -> Track:
    """Centreline from two ordered cone boundaries: midpoints between each point of the
    (densified) left boundary and its closest point on the right boundary."""
    left = np.asarray(left, dtype=float).reshape(-1, 2)
    right = np.asarray(right, dtype=float).reshape(-1, 2)
    if len(left) < 2 or len(right) < 2:
        raise InputDataError(f"track '{name}' ({source}): needs at least 2 left and 2 right cones")
    def gap_is_a_step(b):  # the last cone is as close to the first as neighbouring cones are
        steps = np.hypot(*np.diff(b, axis=0).T)
        return np.hypot(*(b[0] - b[-1])) <= 1.5 * np.median(steps)

    closed = bool(len(left) > 4 and len(right) > 4 and gap_is_a_step(left) and gap_is_a_step(right))
    if closed:  # close both boundaries explicitly
        if np.hypot(*(left[0] - left[-1])) > 1e-9:
            left = np.vstack([left, left[:1]])
        if np.hypot(*(right[0] - right[-1])) > 1e-9:
            right = np.vstack([right, right[:1]])
    lx, ly = _resample_polyline(left[:, 0], left[:, 1], spacing)
    cx, cy = _closest_on_polyline(lx, ly, right[:, 0], right[:, 1])
    mx, my = 0.5 * (lx + cx), 0.5 * (ly + cy)
    if closed:
        mx, my = mx[:-1], my[:-1]
    # drop points closer than a tenth of the spacing (the closest-point map can stall)
    keep = [0]
    for i in range(1, len(mx)):
        if np.hypot(mx[i] - mx[keep[-1]], my[i] - my[keep[-1]]) > 0.1 * spacing:
            keep.append(i)
    return Track(mx[keep], my[keep], closed=closed, name=name, source=source)


def load_fssim_yaml(path: str | Path, name: str | None = None) -> Track:
    """Formula Student cone map (AMZ fssim ``tracks_yaml``: ``cones_left``, ``cones_right``)."""
    import yaml

    from damper_casadi.textfile import read_text

    path = Path(path)
    try:
        data = yaml.safe_load(read_text(path, "track file", InputDataError))
    except yaml.YAMLError as e:
        raise InputDataError(f"track file '{path}' is not valid YAML: {e}") from None
    if not isinstance(data, dict) or "cones_left" not in data or "cones_right" not in data:
        keys = ", ".join(data) if isinstance(data, dict) else type(data).__name__
        raise InputDataError(f"track file '{path}': expected 'cones_left' and 'cones_right' lists; found {keys}")
    try:
        left = np.array(data["cones_left"], dtype=float)
        right = np.array(data["cones_right"], dtype=float)
    except (TypeError, ValueError) as e:
        raise InputDataError(f"track file '{path}': cones must be [x, y] pairs ({e})") from None
    track = centreline_from_cones(left, right, name or path.stem, str(path))
    r_min = _min_turn_radius(track)
    if r_min < 2.0:
        raise InputDataError(
            f"track file '{path}': the cones do not bound a single track (the centreline turns on a "
            f"{r_min:.2f} m radius; a figure-eight skidpad is one such layout); use a trackdrive or "
            "acceleration map, or the built-in 'skidpad'"
        )
    return track


def _min_turn_radius(track: Track) -> float:
    """Smallest circumradius of three centreline points about 2 m apart."""
    x, y = track.x, track.y
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    si = np.arange(0.0, s[-1], 2.0)
    if si.size < 3:
        return np.inf
    px, py = np.interp(si, s, x), np.interp(si, s, y)
    a = np.hypot(px[1:-1] - px[:-2], py[1:-1] - py[:-2])
    b = np.hypot(px[2:] - px[1:-1], py[2:] - py[1:-1])
    c = np.hypot(px[2:] - px[:-2], py[2:] - py[:-2])
    cross = np.abs((px[1:-1] - px[:-2]) * (py[2:] - py[:-2]) - (py[1:-1] - py[:-2]) * (px[2:] - px[:-2]))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = a * b * c / (2 * cross)
    return float(np.nanmin(r)) if np.any(np.isfinite(r)) else np.inf


def _read_numeric_csv(path: Path, min_cols: int):
    from damper_casadi.textfile import read_text

    text = read_text(path, "track file", InputDataError)
    rows: list[Any] = []
    header = None
    for line_no, row in enumerate(csv.reader(text.splitlines()), 1):
        if not row or not "".join(row).strip():
            continue
        if row[0].lstrip().startswith("#"):
            header = [c.strip().lstrip("#").strip() for c in row]
            continue
        try:
            vals = [float(c) for c in row]
        except ValueError:
            if not rows and header is None:
                header = [c.strip() for c in row]
                continue
            raise InputDataError(f"track file '{path}' row {line_no}: {row!r} is not numeric") from None
        if len(vals) < min_cols:
            raise InputDataError(f"track file '{path}' row {line_no}: expected at least {min_cols} columns")
        rows.append(vals)
    if len(rows) < 4:
        raise InputDataError(f"track file '{path}': needs at least 4 rows of coordinates, found {len(rows)}")
    return header, np.array(rows)


def load_tumftm_csv(path: str | Path, name: str | None = None) -> Track:
    """TUMFTM racetrack-database centreline: ``# x_m,y_m,w_tr_right_m,w_tr_left_m`` (closed)."""
    path = Path(path)
    _, a = _read_numeric_csv(path, 2)
    return Track(a[:, 0], a[:, 1], closed=True, name=name or path.stem, source=str(path))


def load_xy_csv(path: str | Path, closed: bool = True, name: str | None = None) -> Track:
    """A plain CSV of centreline points ``x,y`` [m] (an optional header row is skipped)."""
    path = Path(path)
    _, a = _read_numeric_csv(path, 2)
    return Track(a[:, 0], a[:, 1], closed=closed, name=name or path.stem, source=str(path))


def bundled_track_path(name: str) -> Path:
    return Path(str(resources.files("damper_casadi") / "data" / "tracks" / BUNDLED_TRACKS[name]))


def skidpad(radius: float = 9.125, spacing: float = 0.25) -> Track:
    """The Formula Student skidpad as a closed figure-eight: one circle clockwise, one
    anticlockwise, each of centreline ``radius`` [m] (15.25 m inner diameter + 3 m lane)."""
    n = max(int(np.ceil(2 * np.pi * radius / spacing)), 16)
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    # right circle (centre (0, -R)), driven clockwise from the origin, then the left
    # circle (centre (0, +R)) anticlockwise; both pass through the origin heading +x
    xr, yr = radius * np.sin(a), -radius + radius * np.cos(a)
    xl, yl = radius * np.sin(a), radius - radius * np.cos(a)
    return Track(np.concatenate([xr, xl]), np.concatenate([yr, yl]), closed=True, name="skidpad",
                 source=GENERATED_TRACKS["skidpad"])


def load_track(ref: str | Path) -> Track:
    """A track map, bundled or from a file.

    Parameters
    ----------
    ref : str or Path
        A bundled map by name (``FSG``, ``skidpad``) or a file: a ``.yaml`` cone map, or a
        ``.csv`` (TUMFTM when its header names ``x_m``/``w_tr``, plain x,y [m] otherwise).

    Returns
    -------
    Track"""
    s = str(ref)
    p = Path(s)
    if not p.exists():  # a bundled name in any case ("fsg", "Skidpad"); a file of that name wins
        s = next((n for n in (*BUNDLED_TRACKS, *GENERATED_TRACKS) if n.lower() == s.lower()), s)
    if s in BUNDLED_TRACKS:
        return load_fssim_yaml(bundled_track_path(s), name=s)
    if s == "skidpad":
        return skidpad()
    if not p.exists():
        raise InputDataError(
            f"track '{s}' is neither a bundled map ({', '.join([*BUNDLED_TRACKS, *GENERATED_TRACKS])}) "
            "nor an existing file"
        )
    if p.suffix.lower() in (".yaml", ".yml"):
        return load_fssim_yaml(p)
    if p.suffix.lower() == ".csv":
        head = p.read_text(encoding="utf-8", errors="replace")[:200].lower()
        if "x_m" in head or "w_tr" in head:
            return load_tumftm_csv(p)
        return load_xy_csv(p)
    raise InputDataError(f"track file '{p}': unknown format '{p.suffix}'; use a cone-map .yaml or an x,y .csv")
