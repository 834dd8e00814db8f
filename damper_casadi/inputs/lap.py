"""The Lap: accelerations and speed on a uniform time grid, with CSV input and output.

Sign conventions (ISO 8855, vehicle axes): ``ay`` is the lateral acceleration,
positive to the left (a left turn); ``ax`` longitudinal, positive forward; ``az``
vertical, positive up, *excluding* gravity (zero on a flat track). The models turn them
into the thesis's inputs: roll moment ``m*ay*h``, pitch moment ``m*ax*h`` and heave load.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.inputs.csvtable import name_and_unit
from damper_casadi.inputs.units import to_si

G0 = 9.80665  # standard gravity [m/s^2]

#: CSV columns: (name, SI unit written in the header, channel kind, required)
COLUMNS = (
    ("time", "s", "time", True),
    ("ay", "m/s^2", "acceleration", True),
    ("ax", "m/s^2", "acceleration", True),
    ("az", "m/s^2", "acceleration", True),
    ("speed", "m/s", "speed", True),
    ("distance", "m", "distance", False),
    ("curvature", "1/m", "curvature", False),
    ("x", "m", "length", False),
    ("y", "m", "length", False),
)
FORMAT_LINE = "# damper_casadi lap v1"
#: what a refusal of a column without a unit shows as examples (a logger's usual units)
EXAMPLE_UNITS = {"ay": "g", "ax": "g", "az": "g", "speed": "km/h"}


def _frozen(a) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


#: the most samples a lap may have on its uniform grid (about 28 hours at 5 ms; each
#: channel of such a lap is 160 MB, and a fit keeps several per state)
MAX_SAMPLES = 20_000_000


def grid_samples(duration: float, dt: float, what: str) -> int:
    """The samples of a uniform grid of step ``dt`` over ``duration`` [s], refused with the
    number before anything is allocated when it exceeds :data:`MAX_SAMPLES`."""
    n = math.floor(duration / dt + 1e-9) + 1 if math.isfinite(duration / dt) else math.inf
    if not n <= MAX_SAMPLES:
        raise InputDataError(
            f"{what}: {duration:g} s at a step of {dt:g} s is {n:,.0f} samples (about "
            f"{8 * 10 * n / 1e9:,.1f} GB for ten channels); at most {MAX_SAMPLES:,} samples are allowed "
            f"({MAX_SAMPLES * dt:,.0f} s at this step): use a longer step or a shorter lap")
    return int(n)


@dataclass(frozen=True)
class Lap:
    """A validated time series on a uniform grid.

    Parameters
    ----------
    t : array
        Time [s], uniform, strictly increasing.
    ay, ax, az : array
        Lateral (left +), longitudinal (forward +) and vertical (up +, without
        gravity) acceleration [m/s^2].
    speed : array
        Speed [m/s], not negative.
    distance, curvature, x, y : array, optional
        Distance travelled [m], path curvature [1/m] (left turn +), and the position
        on the track map [m] for plots.
    name, source : str
        What the lap is and where it came from.
    lap_time : float, optional
        Time of one lap [s] when the series holds several laps of a track.
    """

    t: np.ndarray
    ay: np.ndarray
    ax: np.ndarray
    az: np.ndarray
    speed: np.ndarray
    distance: np.ndarray | None = None
    curvature: np.ndarray | None = None
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    name: str = "lap"
    source: str = ""
    lap_time: float | None = None
    meta: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"Lap({self.name!r}, {self.n} samples at {self.dt * 1000:.4g} ms, {self.duration:.4g} s"
                + (f", source {self.source!r}" if self.source else "") + ")")

    def __post_init__(self) -> None:
        for f in ("t", "ay", "ax", "az", "speed", "distance", "curvature", "x", "y"):
            object.__setattr__(self, f, _frozen(getattr(self, f)))
        n = self.t.size
        where = f"lap '{self.name}'"
        if self.t.ndim != 1 or n < 2:
            raise InputDataError(f"{where}: needs at least 2 samples of time, got {n}")
        for f in ("ay", "ax", "az", "speed", "distance", "curvature", "x", "y"):
            a = getattr(self, f)
            if a is None:
                continue
            if a.shape != (n,):
                raise InputDataError(f"{where}: channel '{f}' has {a.size} samples, time has {n}")
        for f in ("t", "ay", "ax", "az", "speed", "distance", "curvature", "x", "y"):
            a = getattr(self, f)
            if a is not None and not np.all(np.isfinite(a)):
                i = int(np.nonzero(~np.isfinite(a))[0][0])
                raise InputDataError(f"{where}: channel '{f}' is not finite at sample {i}")
        d = np.diff(self.t)
        if np.any(d <= 0):
            i = int(np.nonzero(d <= 0)[0][0]) + 1
            raise InputDataError(f"{where}: time does not increase at sample {i} (t = {self.t[i]:g} s)")
        if np.max(np.abs(d - d.mean())) > 1e-6 * d.mean() + 1e-12:
            raise InputDataError(f"{where}: time is not on a uniform grid (steps from {d.min():g} to {d.max():g} s); resample it")
        if np.any(self.speed < 0):
            i = int(np.nonzero(self.speed < 0)[0][0])
            raise InputDataError(f"{where}: speed is negative at sample {i}")
        if self.lap_time is not None and (isinstance(self.lap_time, bool) or not isinstance(self.lap_time, (int, float))
                                          or not math.isfinite(self.lap_time) or self.lap_time <= 0):
            raise InputDataError(f"{where}: lap_time = {self.lap_time!r} must be a number of seconds > 0 "
                                 f"(the time of one lap)")

    # --- properties -------------------------------------------------------------------

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> float:
        return float((self.t[-1] - self.t[0]) / (self.n - 1))

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def travelled(self) -> np.ndarray:
        """Distance travelled [m]: the distance channel, or the integral of speed."""
        if self.distance is not None:
            return np.asarray(self.distance)
        s = np.concatenate([[0.0], np.cumsum(0.5 * (self.speed[1:] + self.speed[:-1]) * np.diff(self.t))])
        return s

    def summary(self) -> dict:
        """The figures ``damper-casadi lap ... --json`` prints."""
        s = self.travelled
        return {
            "name": self.name,
            "duration_s": self.duration,
            "lap_time_s": float(self.lap_time) if self.lap_time is not None else self.duration,
            "max_ay_g": float(np.max(np.abs(self.ay)) / G0),
            "max_ax_g": float(np.max(self.ax) / G0),
            "min_ax_g": float(np.min(self.ax) / G0),
            "distance_m": float(s[-1] - s[0]),
            "mean_speed_m_s": float((s[-1] - s[0]) / self.duration),
            "max_speed_m_s": float(np.max(self.speed)),
            "samples": self.n,
            "dt_s": self.dt,
        }

    # --- transformations ----------------------------------------------------------------

    def resample(self, dt: float, duration: float | None = None) -> "Lap":
        """The lap resampled onto a uniform step.

        The same lap on a new uniform grid of step ``dt`` [s] (linear interpolation), over
        its first ``duration`` seconds when given."""
        if not dt > 0:
            raise InputDataError(f"lap '{self.name}': dt must be positive, got {dt}")
        span = self.duration if duration is None else min(float(duration), self.duration)
        n = grid_samples(span, dt, f"lap '{self.name}'")
        if n < 2:
            raise InputDataError(f"lap '{self.name}': dt = {dt} s is longer than the lap ({self.duration} s)")
        t = self.t[0] + dt * np.arange(n)

        def r(a):
            return None if a is None else np.interp(t, self.t, a)

        return Lap(
            t, r(self.ay), r(self.ax), r(self.az), r(self.speed), r(self.distance), r(self.curvature),
            r(self.x), r(self.y), self.name, self.source, self.lap_time, dict(self.meta),
        )

    def window(self, t0: float, t1: float) -> "Lap":
        """The samples with ``t0 <= t <= t1``, time restarting at zero."""
        k = (self.t >= t0 - 1e-12) & (self.t <= t1 + 1e-12)
        if k.sum() < 2:
            raise InputDataError(f"lap '{self.name}': window [{t0}, {t1}] s holds fewer than 2 samples")

        def c(a):
            return None if a is None else a[k]

        t = self.t[k] - self.t[k][0]
        dist = None if self.distance is None else self.distance[k] - self.distance[k][0]
        return Lap(t, c(self.ay), c(self.ax), c(self.az), c(self.speed), dist, c(self.curvature), c(self.x),
                   c(self.y), f"{self.name} [{t0:g}-{t1:g} s]", self.source, None, dict(self.meta))

    def moments(self, mass: float, cg_height: float) -> dict[str, np.ndarray]:
        """The thesis's roll and pitch moments and heave load of the lap.

        The thesis's inputs: roll moment ``m*ay*h`` and pitch moment ``m*ax*h`` [N*m],
        and the heave load ``m*az`` [N] (section 4.3.1).

        Parameters
        ----------
        mass : float
            The (sprung) mass ``m`` [kg].
        cg_height : float
            Its centre of gravity's height ``h`` above the roll and pitch axes [m].
        """
        return {
            "roll_moment": mass * cg_height * np.asarray(self.ay),
            "pitch_moment": mass * cg_height * np.asarray(self.ax),
            "heave_load": mass * np.asarray(self.az),
        }

    # --- CSV ------------------------------------------------------------------------------

    def _columns(self) -> list[tuple[str, str]]:
        return [(n, u) for n, u, _, req in COLUMNS if req or getattr(self, n) is not None]

    def _metadata(self) -> dict[str, str]:
        """The CSV's ``# key: value`` lines (a DataFrame's ``attrs``)."""
        meta = {"name": str(self.name)}
        if self.source:
            meta["source"] = str(self.source)
        if self.lap_time is not None:
            meta["lap_time_s"] = repr(self.lap_time)
        if self.meta.get("track_length_m"):
            meta["track_length_m"] = repr(float(self.meta["track_length_m"]))
        if self.meta.get("jerk_limit"):
            meta["jerk_limit"] = " ".join(str(self.meta["jerk_limit"]).split())
        return meta

    def to_csv(self, path: str | Path) -> Path:
        """Write the lap as CSV with its units.

        Write the lap as CSV with a units header; written to a temporary file first, so a
        failure never leaves a half-written file.

        Parameters
        ----------
        path : str or Path
            The CSV file to write (its folder must exist).
        """
        path = Path(path)
        cols = self._columns()
        buf = io.StringIO()
        buf.write(f"{FORMAT_LINE}\n")
        for k, v in self._metadata().items():
            buf.write(f"# {k}: {v}\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([f"{n} [{u}]" for n, u in cols])
        data = np.column_stack([np.asarray(getattr(self, "t" if n == "time" else n)) for n, _ in cols])
        for row in data:
            w.writerow([repr(float(v)) for v in row])
        write_atomic(path, buf.getvalue())
        return path

    def to_dataframe(self):
        """The lap as a pandas DataFrame.

        The lap as a pandas DataFrame: indexed by ``time [s]``, one column per channel with
        its SI unit in the name (``ay [m/s^2]``, ``speed [m/s]``), the metadata (name, source,
        lap time, track length) in ``attrs``. Needs pandas (``pip install damper-casadi[tables]``)."""
        pd = _pandas("Lap.to_dataframe")
        cols = self._columns()
        df = pd.DataFrame({f"{n} [{u}]": np.asarray(getattr(self, n), dtype=float) for n, u in cols[1:]},
                          index=pd.Index(np.asarray(self.t, dtype=float), name="time [s]"))
        df.attrs.update(self._metadata())
        return df

    @classmethod
    def from_dataframe(cls, df, name: str | None = None) -> "Lap":
        """A lap from a DataFrame: columns (or the index) named like a lap CSV's header, each
        with any unit of its kind (``time [s]``, ``ay [g]``, ``speed [km/h]``; ``time``,
        ``ay``, ``ax``, ``az``, ``speed`` required), metadata from ``attrs``. Read through the
        CSV reader, so it is checked exactly as a lap file is."""
        _pandas("Lap.from_dataframe")
        where = f"DataFrame '{name or df.attrs.get('name', 'lap')}'"
        frame = df.reset_index() if df.index.name is not None else df
        buf = io.StringIO()
        meta = {k: str(v) for k, v in df.attrs.items() if k in ("name", "source", "lap_time_s", "track_length_m",
                                                                 "jerk_limit")}
        if name is not None:
            meta["name"] = name
        meta.setdefault("name", "dataframe")
        meta.setdefault("source", "a pandas DataFrame")
        for k, v in meta.items():
            buf.write(f"# {k}: {' '.join(v.split())}\n")
        frame.to_csv(buf, index=False, lineterminator="\n", float_format=lambda v: repr(float(v)), na_rep="nan")
        return cls._from_text(buf.getvalue(), where, meta["name"], rows_from=0)  # rows as df.iloc counts them

    @classmethod
    def from_csv(cls, path: str | Path, assume_si: bool = False) -> "Lap":
        """Read a lap CSV (the format of :meth:`to_csv`; header units may be any unit of
        the right kind, e.g. ``ay [g]`` or ``speed [km/h]``).

        Parameters
        ----------
        path : str or Path
            The lap CSV.
        assume_si : bool
            Read a column whose header has no unit (``ay`` rather than ``ay [g]``) as SI;
            without it such a column is refused, never guessed (a log in g and km/h read as
            SI is a lap 9.8 times too gentle and 3.6 times too fast)."""
        from damper_casadi.textfile import read_text

        path = Path(path)
        text = read_text(path, "lap file", InputDataError, encoding="utf-8-sig")  # a spreadsheet's BOM
        return cls._from_text(text, f"lap file '{path}'", path.stem, str(path), assume_si=assume_si,
                              fix=f"damper-casadi lap show {path} --assume-si --out LAP.csv")

    @classmethod
    def _from_text(cls, text: str, where: str, stem: str, default_source: str = "",
                   rows_from: int | None = None, assume_si: bool = False, fix: str = "") -> "Lap":
        """A lap from a lap CSV's text; ``where`` names it in errors, which count rows as the
        file's lines, or from ``rows_from`` at the first data row (a DataFrame's positions).
        A column without a unit is refused unless ``assume_si`` (``fix`` names the command that
        rewrites the file with SI units)."""
        meta: dict[str, str] = {}
        lines = text.splitlines()
        body_start = 0
        for i, line in enumerate(lines):
            if line.startswith("#"):
                if ":" in line:
                    k, v = line[1:].split(":", 1)
                    meta[k.strip()] = v.strip()
                body_start = i + 1
            else:
                break
        rows = list(csv.reader(lines[body_start:]))

        def row_no(r: int) -> int:  # data row r as the file's line, or a DataFrame's position
            return body_start + 2 + r if rows_from is None else rows_from + r

        if not rows:
            raise InputDataError(f"{where}: no header row")
        header = [h.strip() for h in rows[0]]
        parsed: dict[str, Any] = {}
        for j, h in enumerate(header):
            name, unit = name_and_unit(h)
            if name in parsed:
                raise InputDataError(f"{where}: column '{name}' appears twice (columns {parsed[name][0] + 1} "
                                     f"and {j + 1}); which one is meant?")
            parsed[name] = (j, unit)
        kinds = {n: (k, req) for n, _, k, req in COLUMNS}
        missing = [n for n, (k, req) in kinds.items() if req and n not in parsed]
        if missing:
            raise InputDataError(
                f"{where}: missing column(s) {', '.join(missing)}; columns found: {', '.join(header)}"
            )
        bare = [n for n, (j, unit) in parsed.items() if n in kinds and not unit]
        if bare and not assume_si:
            si = dict((n, u) for n, u, _, _ in COLUMNS)
            raise InputDataError(
                f"{where}: column(s) {', '.join(bare)} have no unit in the header, and a unit is never guessed (a "
                f"log in g and km/h is not SI): write each with its unit, e.g. "
                f"{', '.join(f'{n} [{EXAMPLE_UNITS.get(n, si[n])}]' for n in bare)}"
                + (f"; or, if they are SI ({', '.join(f'{n} [{si[n]}]' for n in bare)}), rewrite the file with "
                   f"its units: {fix}" if fix else ""))
        data = rows[1:]
        channels = {}
        for name, (j, unit) in parsed.items():
            if name not in kinds:
                continue
            vals = np.empty(len(data))
            for r, row in enumerate(data):
                line_no = row_no(r)
                try:
                    vals[r] = float(row[j])
                except (ValueError, IndexError):
                    cell = row[j] if j < len(row) else "<missing>"
                    raise InputDataError(
                        f"{where}: column '{name}' row {line_no}: {cell!r} is not a number"
                    ) from None
                if not math.isfinite(vals[r]):
                    raise InputDataError(f"{where}: column '{name}' row {line_no}: {row[j]!r} is not finite")
            channels[name] = to_si(vals, unit or dict((n, u) for n, u, _, _ in COLUMNS)[name], kinds[name][0],
                                   f"{where}: column '{name}'")
        t = channels.pop("time")
        d = np.diff(t)
        if np.any(d <= 0):
            r = int(np.nonzero(d <= 0)[0][0]) + 1
            raise InputDataError(f"{where}: column 'time' row {row_no(r)}: time does not increase")
        lap_time = None
        if "lap_time_s" in meta:
            try:
                lap_time = float(meta["lap_time_s"])
            except ValueError:
                raise InputDataError(f"{where}: metadata lap_time_s = {meta['lap_time_s']!r} is not a number "
                                     f"(the time of one lap [s], > 0)") from None
        kept: dict[str, Any] = {k: meta[k] for k in ("jerk_limit",) if k in meta}
        if "track_length_m" in meta:  # a closed circuit's length: its road repeats every lap
            try:
                kept["track_length_m"] = float(meta["track_length_m"])
            except ValueError:
                kept["track_length_m"] = float("nan")
            if not (math.isfinite(kept["track_length_m"]) and kept["track_length_m"] > 0):
                raise InputDataError(f"{where}: metadata track_length_m = {meta['track_length_m']!r} must be "
                                     f"a positive number (the length of one lap of a closed circuit [m]; its road "
                                     f"repeats every lap)")
        try:
            return cls(t=t, name=meta.get("name", stem), source=meta.get("source", default_source),
                       lap_time=lap_time, meta=kept, **channels)
        except InputDataError as e:
            raise InputDataError(f"{where}: {e}") from None


def _pandas(what: str):
    try:
        import pandas
    except ImportError:
        raise InputDataError(f"{what} needs pandas: pip install 'damper-casadi[tables]' (or pandas)") from None
    return pandas


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    from damper_casadi.textfile import atomic_output

    with atomic_output(path, "output", InputDataError) as tmp:
        tmp.write_text(text, encoding="utf-8")
