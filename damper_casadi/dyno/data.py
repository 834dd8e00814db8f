"""Shock-dyno data read from CSV: the points a law is fitted to, per adjuster setting.

Two layouts, told apart by their columns (headers carry units as the lap reader's do:
``velocity [in/s]``, ``force [lbf]``; a missing unit is refused, never guessed):

- **a peak table** (Roehrig, Intercomp and most shops export one): one row a point, the columns
  ``velocity [UNIT]`` and ``force [UNIT]``, signed with bump (compression) positive, or given as
  magnitudes with a ``direction`` column (``bump``/``compression`` or ``rebound``/``extension``);
- **continuous loops**: ``time [UNIT]``, ``position [UNIT]`` (compression positive) and
  ``force [UNIT]``, sampled through sinusoidal strokes; each half cycle gives one point (the
  peak velocity and the force there) and its hysteresis (the gap between the opening and the
  closing branch at half the peak velocity).

Every other column is a setting: a column whose name contains ``click`` is a detent adjuster
(whole clicks, nothing between them), any other (``needle_turns``, ``preload_mm``) a continuous
one. The settings must form a grid (every combination measured). Inside, velocities and
forces are SI in the model's convention, extension (rebound) positive.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.inputs.csvtable import column as _column
from damper_casadi.inputs.csvtable import header as _header
from damper_casadi.inputs.csvtable import rows as _rows
from damper_casadi.inputs.units import to_si
from damper_casadi.texttable import setting_text

#: the least points a setting must have (a law is fitted to each setting)
MIN_POINTS = 3
#: a half cycle of a loop needs this many samples to give a point
MIN_HALF_CYCLE = 8
_BUMP = {"bump", "compression", "comp", "c", "b"}
_REBOUND = {"rebound", "extension", "reb", "ext", "r", "e"}
#: column name -> channel kind (units.CHANNEL_KINDS), the columns that are not settings
_CHANNELS = {"velocity": "speed", "force": "force", "time": "time", "position": "length",
             "displacement": "length"}


@dataclass(frozen=True)
class SettingPoints:
    """One adjuster setting's points.

    Parameters
    ----------
    setting : tuple of float
        The setting's values, in the order of :attr:`DynoData.setting_names`.
    velocity : numpy.ndarray
        Piston velocities [m/s], extension (rebound) positive.
    force : numpy.ndarray
        Forces [N], extension positive.
    rows : tuple of int
        The file's row (line) of each point (for a loop, the row of its peak).
    hysteresis_N : float or None
        A loop's mean gap between opening and closing branches [N]; None for a peak table.
    """

    setting: tuple
    velocity: np.ndarray
    force: np.ndarray
    rows: tuple
    hysteresis_N: float | None = None


@dataclass(frozen=True)
class DynoData:
    """A dyno file read: every setting's points, SI, extension positive.

    Parameters
    ----------
    path : str
    layout : {"peaks", "loops"}
    setting_names : tuple of str
    axes : tuple of tuple of float
        Each setting's distinct values, ascending (the grid).
    continuous : tuple of bool
        Each setting's adjuster: continuous (interpolated between values) or detents.
    settings : tuple of SettingPoints
        Row-major over the grid.
    digest : str
        SHA-256 of the file's bytes.
    units : dict
        Column -> unit as the header wrote it.
    """

    path: str
    layout: str
    setting_names: tuple
    axes: tuple
    continuous: tuple
    settings: tuple
    digest: str
    units: dict

    def label(self, setting: tuple) -> str:
        """``bump_click=2, rebound_click=3`` (``the damper`` without settings)."""
        return ", ".join(f"{n}={setting_text(v)}" for n, v in zip(self.setting_names, setting)) or "the damper"

    def summary(self) -> list[dict]:
        """Per setting: points, velocity and force ranges, hysteresis (JSON-ready)."""
        out = []
        for s in self.settings:
            out.append({**dict(zip(self.setting_names, s.setting)), "points": int(s.velocity.size),
                        "velocity_m_s": [float(s.velocity.min()), float(s.velocity.max())],
                        "force_N": [float(s.force.min()), float(s.force.max())],
                        "hysteresis_N": s.hysteresis_N})
        return out



def _signs(rows, j: int, where: str) -> np.ndarray:
    """+1 for a bump row, -1 for a rebound row (the ``direction`` column)."""
    out = np.empty(len(rows))
    for k, (line, r) in enumerate(rows):
        d = (r[j] if j < len(r) else "").strip().lower()
        if d in _BUMP:
            out[k] = 1.0
        elif d in _REBOUND:
            out[k] = -1.0
        else:
            raise InputDataError(f"{where}: line {line}: direction = {d!r}; allowed: bump, compression, rebound, "
                                 f"extension")
    return out


def read_dyno(path: str | Path) -> DynoData:
    """Read a dyno CSV (a peak table or continuous loops; see the module docstring).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    DynoData

    Raises
    ------
    InputDataError
        Naming the file, line and column: a column without a unit, a value that is not a
        finite number, a setting with fewer than :data:`MIN_POINTS` points, settings that do
        not form a grid, neither layout's columns.
    """
    path = Path(path)
    where = f"dyno file '{path}'"
    fields, rows = _rows(path, "dyno file")
    cols = _header(fields, where)
    units = _units(cols, where)
    layout = "loops" if "time" in cols else "peaks"
    need = ("time", "force") if layout == "loops" else ("velocity", "force")
    missing = [n for n in need if n not in cols]
    if layout == "loops" and "position" not in cols and "displacement" not in cols and "velocity" not in cols:
        missing.append("position")
    if missing or not rows:
        raise InputDataError(f"{where}: {'no data rows' if not missing else 'no column ' + ', '.join(missing)}; a "
                             f"peak table has 'velocity [UNIT]' and 'force [UNIT]' (signed, bump positive), loops "
                             f"have 'time [UNIT]', 'position [UNIT]' and 'force [UNIT]'")
    setting_names = tuple(n for n in cols if n not in _CHANNELS and n != "direction")
    values = np.column_stack([_column(rows, cols[n][0], n, where) for n in setting_names]) if setting_names \
        else np.zeros((len(rows), 0))
    axes = tuple(tuple(sorted({float(x) for x in values[:, i]})) for i in range(len(setting_names)))
    _check_grid(setting_names, axes, values, where)
    groups = _groups(values, axes)
    read = _peaks if layout == "loops" else _table
    settings = tuple(read(rows, cols, units, idx, tuple(a[i] for a, i in zip(axes, key)), where)
                     for key, idx in groups)
    data = DynoData(str(path), layout, setting_names, axes, tuple("click" not in n for n in setting_names),
                    settings, hashlib.sha256(path.read_bytes()).hexdigest(), units)
    for s in settings:
        if s.velocity.size < MIN_POINTS:
            raise InputDataError(f"{where}: setting {data.label(s.setting)} has {s.velocity.size} point(s); a law is "
                                 f"fitted to each setting, which needs at least {MIN_POINTS} (bump and rebound)")
    return data


def _units(cols: dict, where: str) -> dict:
    """The channel columns' units; a channel without one is refused."""
    bare = [n for n in _CHANNELS if n in cols and not cols[n][1]]
    if bare:
        eg = {"velocity": "velocity [in/s]", "force": "force [lbf]", "time": "time [s]", "position": "position [mm]",
              "displacement": "displacement [mm]"}
        raise InputDataError(f"{where}: column(s) {', '.join(bare)} have no unit in the header, and a unit is never "
                             f"guessed (dyno software writes in/s and lbf as often as m/s and N): write each with "
                             f"its unit, e.g. {', '.join(eg[n] for n in bare)}")
    return {n: cols[n][1] for n in _CHANNELS if n in cols}


def _check_grid(names, axes, values, where: str) -> None:
    """Every combination of the settings' values has points."""
    import itertools

    have = {tuple(float(x) for x in row) for row in values}
    combos = list(itertools.product(*axes))
    gaps = [c for c in combos if c not in have]
    if gaps:
        takes = "; ".join(f"{n} takes {', '.join(setting_text(v) for v in a)}" for n, a in zip(names, axes))
        shown = "; ".join(", ".join(f"{n}={setting_text(v)}" for n, v in zip(names, c)) for c in gaps[:3])
        raise InputDataError(f"{where}: the settings do not form a grid ({takes}), but {len(gaps)} of the "
                             f"{len(combos)} combinations have no points ({shown}{'; ...' if len(gaps) > 3 else ''}): "
                             f"a damper map interpolates on a grid, so measure every combination or leave a value out")


def _groups(values: np.ndarray, axes) -> list:
    """(grid index, row indices) of each setting, row-major over the grid."""
    import itertools

    out = []
    for key in itertools.product(*(range(len(a)) for a in axes)):
        target = [a[i] for a, i in zip(axes, key)]
        idx = np.flatnonzero(np.all(values == np.asarray(target, dtype=float), axis=1)) if values.shape[1] \
            else np.arange(values.shape[0])
        out.append((key, idx))
    return out


def _table(rows, cols, units, idx, setting, where) -> SettingPoints:
    """A peak table's points of one setting, turned to the model's sign convention."""
    sub = [rows[i] for i in idx]
    v = to_si(_column(sub, cols["velocity"][0], "velocity", where), units["velocity"], "speed",
              f"{where}, column velocity")
    f = to_si(_column(sub, cols["force"][0], "force", where), units["force"], "force", f"{where}, column force")
    if "direction" in cols:
        s = _signs(sub, cols["direction"][0], where)
        v, f = np.abs(v) * s, np.abs(f) * s
    return SettingPoints(setting, -v, -f, tuple(line for line, _ in sub))


def _peaks(rows, cols, units, idx, setting, where) -> SettingPoints:
    """A loop's points of one setting: each half cycle's peak velocity and the force there."""
    sub = [rows[i] for i in idx]
    t = to_si(_column(sub, cols["time"][0], "time", where), units["time"], "time", f"{where}, column time")
    f = to_si(_column(sub, cols["force"][0], "force", where), units["force"], "force", f"{where}, column force")
    if "velocity" in cols:
        v = to_si(_column(sub, cols["velocity"][0], "velocity", where), units["velocity"], "speed",
                  f"{where}, column velocity")
    else:
        pos = "position" if "position" in cols else "displacement"
        x = to_si(_column(sub, cols[pos][0], pos, where), units[pos], "length", f"{where}, column {pos}")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise InputDataError(f"{where}: line {sub[k][0]}: time does not increase; a loop is a time series")
        v = np.gradient(x, t)
    vel, force, lines, gaps = [], [], [], []
    for a, b in _half_cycles(v):
        k = a + int(np.argmax(np.abs(v[a:b])))
        vel.append(v[k])
        force.append(f[k])
        lines.append(sub[k][0])
        gap = _branch_gap(v[a:b], f[a:b], k - a)
        if gap is not None:
            gaps.append(gap)
    hyst = float(np.mean(gaps)) if gaps else None
    return SettingPoints(setting, -np.asarray(vel, dtype=float), -np.asarray(force, dtype=float), tuple(lines), hyst)


def _half_cycles(v: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges between the velocity's zero crossings (of a 5-sample running mean, so that
    noise about zero does not split a stroke); shorter than :data:`MIN_HALF_CYCLE` dropped."""
    w = min(5, v.size)
    vs = np.convolve(v, np.ones(w) / w, mode="same")
    sign = vs >= 0  # (a turning point logged as exactly zero velocity for a few samples splits once)
    cuts = np.flatnonzero(sign[1:] != sign[:-1]) + 1
    bounds = [0, *cuts.tolist(), v.size]
    return [(a, b) for a, b in zip(bounds, bounds[1:]) if b - a >= MIN_HALF_CYCLE]


def _branch_gap(v, f, k: int) -> float | None:
    """The force between the opening (``|v|`` rising) and closing branch of one half cycle
    at half its peak velocity [N]."""
    s = np.abs(v)
    half = s[k] / 2
    up, down = s[: k + 1], s[k:]
    if up.size < 3 or down.size < 3 or up.min() > half or down.min() > half:
        return None
    if np.max(np.abs(np.diff(s))) > 0.1 * s[k]:  # two strokes joined (a jump in velocity): no one loop
        return None
    i = int(np.flatnonzero(up <= half)[-1])
    j = k + int(np.flatnonzero(down <= half)[0])
    return float(abs(f[i] - f[j]))
