"""Logged telemetry -> Lap: CSV exports with a column map and per-column units.

A column map names, for each channel, the CSV column and its unit::

    {"time": ("Time", "s"), "ay": ("LatAcc", "g"), "speed": ("Speed", "km/h")}

Channels: ``time`` or ``distance`` (a distance-based log becomes time-based through
speed), ``ay`` and ``speed`` (required), ``ax`` (derived from speed when absent), ``az``
(zero when absent) and ``yaw_rate`` (kept for checks). ``--preset openlap`` reads the
OpenTRACK "logged data" export (header block, distance in km, no time column: the
samples are at its ``Export Frequency``, no longitudinal channel).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.inputs.lap import G0, Lap
from damper_casadi.inputs.units import to_si
from damper_casadi.textfile import finite_number

CHANNELS = {
    "time": "time",
    "distance": "distance",
    "ay": "acceleration",
    "ax": "acceleration",
    "az": "acceleration",
    "speed": "speed",
    "yaw_rate": "angular_rate",
}

PRESETS = {
    "openlap": {
        "columns": {
            "distance": ("Distance", "km"),
            "speed": ("Speed", "km/h"),
            "ay": ("Lateral Acceleration", "G"),
            "yaw_rate": ("Yaw Velocity", "deg/s"),
        },
        "rate_from_header": "Export Frequency",
        "units_row": True,
    }
}


@dataclass(frozen=True)
class ImportedLog:
    """A log turned into a :class:`Lap`, with what was derived and the raw yaw rate."""

    lap: Lap
    yaw_rate: np.ndarray | None
    derived: tuple
    rate_hz: float | None


def parse_column_map(spec: str) -> dict:
    """``"time=Time:s,ay=LatAcc:g,speed=Speed:km/h"`` -> column map."""
    out = {}
    for part in [p.strip() for p in spec.split(",") if p.strip()]:
        if "=" not in part:
            raise InputDataError(f"--map entry {part!r}: expected CHANNEL=COLUMN[:UNIT], e.g. ay=LatAcc:g")
        ch, rest = part.split("=", 1)
        ch = ch.strip()
        if ch not in CHANNELS:
            raise InputDataError(f"--map entry {part!r}: unknown channel '{ch}'; channels: {', '.join(CHANNELS)}")
        col, _, unit = rest.partition(":")
        out[ch] = (col.strip(), unit.strip() or None)
    return out


def _read_rows(path: Path):
    from damper_casadi.textfile import read_text

    return list(csv.reader(read_text(path, "log file", InputDataError, encoding="utf-8-sig").splitlines()))


def import_log(
    path: str | Path,
    columns: dict | None = None,
    preset: str | None = None,
    rate_hz: float | None = None,
    dt: float | None = None,
    lowpass_hz: float | None = None,
    scale_to_g: float | None = None,
    ax_smoothing_s: float = 0.5,
) -> ImportedLog:
    """Read a logged run into a :class:`Lap`.

    Parameters
    ----------
    path : path
        The CSV export.
    columns : dict, optional
        Column map ``channel -> (column, unit)`` (merged over the preset's).
    preset : {"openlap"}, optional
    rate_hz : float, optional
        Sample rate when the log has neither time nor distance (or to override both).
    dt : float, optional
        Resample to this step [s] (default: the log's own rate).
    lowpass_hz : float, optional
        Zero-phase 4th-order Butterworth low-pass of all channels [Hz] (the thesis blamed
        an input spike for its inerter fit's poor convergence, section 5.3).
    scale_to_g : float, optional
        Scale ay and ax so that max |ay| equals this grip [g], as the thesis scaled its
        bigger car's lap to the FSAE car.
    ax_smoothing_s : float
        Window [s] of the smoothed derivative of speed used when ``ax`` is absent.

    Raises
    ------
    InputDataError
        Naming the file, column and row of a missing column, a non-number, a NaN,
        non-monotonic time or distance, or a unit of the wrong kind.
    """
    path = Path(path)
    for name, v in (("dt", dt), ("rate_hz", rate_hz), ("lowpass_hz", lowpass_hz), ("scale_to_g", scale_to_g)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0):
            raise InputDataError(f"log import: {name} = {v!r} must be a positive number")
    spec, units_row, rate_key = _column_spec(path, columns, preset)
    header, meta, file_units, data = _log_table(path, _read_rows(path), spec, units_row)
    derived: list = []
    raw = _channels(path, spec, columns, header, file_units, data, derived)
    lines = [ln for ln, _ in data]
    speed = raw["speed"]
    if np.any(speed < 0):
        k = int(np.nonzero(speed < 0)[0][0])
        raise InputDataError(f"log file '{path}': column '{spec['speed'][0]}' row {lines[k]}: speed is negative")
    t, rate_hz = _time_base(path, spec, raw, lines, meta, rate_key, rate_hz, derived)
    step = dt if dt is not None else (1.0 / rate_hz if rate_hz else float(np.median(np.diff(t))))
    ch, tg = _on_grid(path, raw, t, step, lowpass_hz, ax_smoothing_s, scale_to_g, derived)
    lap = Lap(
        t=tg - tg[0],
        ay=ch["ay"],
        ax=ch["ax"],
        az=ch["az"],
        speed=ch["speed"],
        distance=ch.get("distance"),
        name=meta.get("Name", [path.stem])[0] or path.stem,
        source=str(path),
        meta={"derived": derived, "preset": preset},
    )
    return ImportedLog(lap, ch.get("yaw_rate"), tuple(derived), rate_hz)


def _column_spec(path: Path, columns: dict | None, preset: str | None):
    """The column map (the preset's, the given map over it): ``(channel -> (column, unit),
    whether a units row follows the header, the header key of the sample rate)``."""
    spec: dict = {}
    units_row = False
    rate_key = None
    if preset is not None:
        if preset not in PRESETS:
            raise InputDataError(f"unknown log preset '{preset}'; presets: {', '.join(PRESETS)}")
        spec.update(PRESETS[preset]["columns"])
        units_row = PRESETS[preset].get("units_row", False)
        rate_key = PRESETS[preset].get("rate_from_header")
    if columns:
        for ch, v in columns.items():
            if ch not in CHANNELS:
                raise InputDataError(f"column map: unknown channel '{ch}'; channels: {', '.join(CHANNELS)}")
            spec[ch] = v if isinstance(v, tuple) else (v, None)
    if not spec:
        raise InputDataError(f"log file '{path}': give a column map (--map) or a preset (--preset openlap)")
    for ch in ("ay", "speed"):
        if ch not in spec:
            raise InputDataError(f"log file '{path}': the column map has no '{ch}' channel (required)")
    return spec, units_row, rate_key


def _log_table(path: Path, rows: list, spec: dict, units_row: bool):
    """The header row (the first with every mapped column), the header block above it, the
    units row below it (where there is one) and the data rows with their line numbers."""
    wanted = [c for c, _ in spec.values()]
    header_idx = None
    for i, row in enumerate(rows):
        cells = [c.strip() for c in row]
        if all(w in cells for w in wanted):
            header_idx = i
            break
    if header_idx is None:
        # report the best candidate header: the row with most matching names
        best = max(rows, key=lambda r: sum(c.strip() in wanted for c in r), default=[])
        have = [c.strip() for c in best if c.strip()]
        missing = [w for w in wanted if w not in have]
        raise InputDataError(
            f"log file '{path}': missing column(s) {', '.join(repr(m) for m in missing)}; "
            f"columns found: {', '.join(repr(h) for h in have) or 'none'}"
        )
    header = [c.strip() for c in rows[header_idx]]
    # header block (key, value, unit) above the column names
    meta = {r[0].strip(): [c.strip() for c in r[1:]] for r in rows[:header_idx] if r and r[0].strip()}
    first_data = header_idx + 1
    file_units = {}
    if units_row or (first_data < len(rows) and rows[first_data] and not _is_number(rows[first_data][header.index(wanted[0])])):
        ur = [c.strip() for c in rows[first_data]] if first_data < len(rows) else []
        file_units = {h: (ur[j] if j < len(ur) else "") for j, h in enumerate(header)}
        first_data += 1
    # data rows: skip blank ones, keep file line numbers for messages
    data = [(i + 1, rows[i]) for i in range(first_data, len(rows)) if rows[i] and "".join(rows[i]).strip()]
    if len(data) < 2:
        raise InputDataError(f"log file '{path}': fewer than 2 data rows")
    return header, meta, file_units, data


def _channels(path: Path, spec: dict, columns, header, file_units: dict, data, derived: list) -> dict:
    """Each mapped channel's values in SI. The file's own units row wins over a preset's
    assumption; a unit given explicitly in the column map must agree with the file's row."""
    explicit = {ch: (v[1] if isinstance(v, tuple) else None) for ch, v in (columns or {}).items()}
    raw = {}
    for ch, (col, unit) in spec.items():
        j = header.index(col)
        fu = file_units.get(col, "")
        if fu:
            mine = explicit.get(ch)
            if mine:
                a = to_si(np.ones(1), mine, CHANNELS[ch], f"column map {ch}={col}:{mine}")
                b = to_si(np.ones(1), fu, CHANNELS[ch], f"log file '{path}': column '{col}' ({ch}), units row")
                if not np.allclose(a, b, rtol=1e-9):
                    raise InputDataError(
                        f"log file '{path}': column '{col}' ({ch}) is in '{fu}' by the file's units row, but the "
                        f"column map says '{mine}'; drop the map's unit or correct it"
                    )
            elif unit and unit != fu:
                derived.append(f"column '{col}' ({ch}) read in '{fu}' as its units row says (the preset assumes "
                               f"'{unit}')")
            unit = fu
        u = unit if unit is not None else fu
        if (u is None or u == "") and CHANNELS[ch] not in ("angular_rate",) and not file_units:
            raise InputDataError(f"log file '{path}': column '{col}' ({ch}) has no unit; give one as {ch}={col}:UNIT")
        vals = np.empty(len(data))
        for k, (line_no, r) in enumerate(data):
            cell = r[j].strip() if j < len(r) else ""
            vals[k] = finite_number(cell, f"log file '{path}': column '{col}' row {line_no}", InputDataError)
        raw[ch] = to_si(vals, u or "", CHANNELS[ch], f"log file '{path}': column '{col}' ({ch})")
    return raw


def _time_base(path: Path, spec: dict, raw: dict, lines, meta: dict, rate_key, rate_hz, derived: list):
    """The samples' times: an explicit rate, else a time column, else distance and speed, else
    the header's rate: ``(t [s], rate [Hz] or None)``."""
    header_rate = None
    if rate_key is not None and rate_key in meta:
        try:
            header_rate = float(meta[rate_key][0])
        except (ValueError, IndexError):
            raise InputDataError(f"log file '{path}': header '{rate_key}' is not a number") from None
    n = len(lines)
    if rate_hz is not None:
        if not rate_hz > 0:
            raise InputDataError(f"log file '{path}': sample rate {rate_hz} Hz must be positive")
        derived.append(f"time from the given sample rate ({rate_hz:g} Hz)")
        if "distance" in spec:
            _check_increasing(raw["distance"], path, spec["distance"][0], lines, strict=False)
        return np.arange(n) / rate_hz, rate_hz
    if "time" in spec:
        _check_increasing(raw["time"], path, spec["time"][0], lines, strict=True)
        return raw["time"], rate_hz
    if "distance" in spec:
        return _time_from_distance(path, spec, raw, lines, header_rate, rate_key, derived)
    if header_rate is not None:
        derived.append(f"time from the header's {rate_key} ({header_rate:g} Hz)")
        return np.arange(n) / header_rate, header_rate
    raise InputDataError(f"log file '{path}': no time base: map a 'time' or 'distance' column, or give --rate")


def _time_from_distance(path: Path, spec: dict, raw: dict, lines, header_rate, rate_key, derived: list):
    """Times from distance and speed: ``dt = ds / v`` where the log is sampled at uniform
    distance, else the uniform period that makes the distance travelled equal the integral of
    speed (a time-sampled log whose distance is quantised)."""
    s, speed = raw["distance"], raw["speed"]
    col = spec["distance"][0]
    _check_increasing(s, path, col, lines, strict=False)
    ds = np.diff(s)
    vm = 0.5 * (speed[1:] + speed[:-1])
    moving = ds > 0
    if moving.sum() < 2:
        raise InputDataError(f"log file '{path}': column '{col}' never increases; no time base")
    spread = np.std(ds[moving]) / np.mean(ds[moving])
    if spread < 0.05 and np.all(ds > 0):
        if np.any(vm <= 0):
            k = int(np.nonzero(vm <= 0)[0][0]) + 1
            raise InputDataError(
                f"log file '{path}': column '{spec['speed'][0]}' row {lines[k]}: zero speed, so distance "
                "cannot be turned into time; give the sample rate (--rate)"
            )
        derived.append("time from distance and speed (distance-sampled log)")
        return np.concatenate([[0.0], np.cumsum(ds / vm)]), None
    total = float(s[-1] - s[0])
    period = total / float(np.sum(vm))
    note = f"time from distance and speed: a uniform {1 / period:.4g} Hz makes the {total:.0f} m travelled " \
           "equal the integral of speed"
    if header_rate and abs(header_rate * period - 1) > 0.05:
        note += f" (the header's {rate_key} of {header_rate:g} Hz does not: it would give a mean speed " \
                f"of {total * header_rate / len(lines):.1f} m/s against a logged maximum of {speed.max():.1f} m/s)"
    derived.append(note)
    return period * np.arange(len(lines)), 1.0 / period


def _on_grid(path: Path, raw: dict, t, step: float, lowpass_hz, ax_smoothing_s: float, scale_to_g, derived: list):
    """The channels on a uniform grid of ``step``, low-passed, with ``ax`` from the speed and
    ``az = 0`` where the log has neither, scaled to a peak grip where asked: ``(channels, t)``."""
    from damper_casadi.inputs.lap import grid_samples

    n = grid_samples(float(t[-1] - t[0]), step, f"log file '{path}'")
    tg = t[0] + step * np.arange(n)
    ch = {k: np.interp(tg, t, v) for k, v in raw.items() if k not in ("time",)}
    if lowpass_hz is not None:
        ch = {k: _lowpass(v, lowpass_hz, step, path) for k, v in ch.items()}
        derived.append(f"zero-phase low-pass at {lowpass_hz:g} Hz")
    ch["speed"] = np.maximum(ch["speed"], 0.0)
    if "ax" not in ch:
        ch["ax"] = _smoothed_derivative(ch["speed"], step, ax_smoothing_s)
        derived.append(f"ax from the derivative of speed (smoothed over {ax_smoothing_s:g} s)")
    if "az" not in ch:
        ch["az"] = np.zeros(n)
        derived.append("az = 0 (no vertical channel)")
    if scale_to_g is not None:
        peak = np.max(np.abs(ch["ay"])) / G0
        if not (scale_to_g > 0 and peak > 0):
            raise InputDataError(f"log file '{path}': cannot scale to {scale_to_g} g (peak |ay| is {peak:.3g} g)")
        f = scale_to_g / peak
        ch["ay"] = ch["ay"] * f
        ch["ax"] = ch["ax"] * f
        derived.append(f"ay and ax scaled by {f:.4g} to a peak of {scale_to_g:g} g")
    return ch, tg


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _check_increasing(a, path, col, lines, strict: bool) -> None:
    d = np.diff(a)
    bad = d <= 0 if strict else d < 0
    if np.any(bad):
        k = int(np.nonzero(bad)[0][0]) + 1
        what = "increase" if strict else "not decrease"
        raise InputDataError(
            f"log file '{path}': column '{col}' row {lines[k]}: not monotonic "
            f"({a[k - 1]:g} then {a[k]:g}; it must {what})"
        )


def _lowpass(x, fc, step, path):
    import scipy.signal

    nyq = 0.5 / step
    if not (0 < fc < nyq):
        raise InputDataError(f"log file '{path}': low-pass cutoff {fc} Hz must lie between 0 and {nyq:g} Hz")
    b, a = scipy.signal.butter(4, fc / nyq)
    return scipy.signal.filtfilt(b, a, x, method="gust")


def _smoothed_derivative(v, step, window_s):
    import scipy.signal

    w = max(5, int(round(window_s / step)) | 1)
    if w >= v.size:
        w = (v.size - 1) | 1
        if w < 5:
            return np.gradient(v, step)
    return scipy.signal.savgol_filter(v, w, 2, deriv=1, delta=step, mode="interp")
