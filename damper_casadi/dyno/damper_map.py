"""The damper map: an adjustable damper's settings -> its law's parameters, as a TOML file.

``damper-casadi dyno import DATA --law LAW --map OUT.toml`` writes one from a dyno file (every
setting's least-squares fit, :mod:`~damper_casadi.dyno.lawfit`); ``damper-casadi clicks`` and
Python take it. Between the measured values of a continuous adjuster (needle turns) the map
interpolates the parameters (cubic where every adjuster has four values or more, else linear);
between the clicks of a detent adjuster it refuses, except in the continuous relaxation of the
clicks search, which asks for it (``relaxed=True``).

The file::

    [map]
    law = "knee"                         # the models' damper option names
    travel_bump_m = 0.025                # optional: the damper's travel to its stops (clicks puts the
    travel_rebound_m = 0.025             # car's bump and droop stops there)
    parameters = ["c1", "c2", "vt"]
    units = ["N*s/m", "N*s/m", "m/s"]    # SI, extension (rebound) positive, at the damper
    settings = ["bump_click", "rebound_click"]
    continuous = [false, false]
    data = "dyno.csv"
    data_sha256 = "..."

    [[point]]                            # one per setting, a grid
    setting = [0, 0]
    values = [3012.5, 801.2, 0.051]
    rms_N = 11.8
    worst_N = 27.0
    points = 18
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from damper_casadi.errors import InputDataError
from damper_casadi.texttable import plain_number, setting_text

MAP_KEYS = ("law", "parameters", "units", "settings", "continuous", "data", "data_sha256", "convention",
            "travel_bump_m", "travel_rebound_m")
POINT_KEYS = ("setting", "values", "rms_N", "worst_N", "worst_velocity_m_s", "points", "hysteresis_N")
CONVENTION = "SI, extension (rebound) velocity and force positive, at the damper"


@dataclass(frozen=True)
class DamperMap:
    """An adjustable damper's law parameters over its settings' grid.

    Parameters
    ----------
    law : str
        The law (a models' ``damper`` option name: ``knee``, ``asymmetric_knee``, ...).
    parameters : tuple of str
        The law's parameter names without an axle suffix (``c1``, ``c2``, ``vt``).
    units : tuple of str
    setting_names : tuple of str
    axes : tuple of tuple of float
        Each setting's values, ascending.
    continuous : tuple of bool
        Each adjuster: continuous, or detents (no value between its clicks).
    table : numpy.ndarray
        Shape ``(*grid, len(parameters))``: the parameters [SI] at every setting.
    rms_N : numpy.ndarray
        Shape ``grid``: each setting's fit residual RMS [N].
    records : tuple of dict
        Each setting's point record as the file has it (row-major).
    data, data_sha256 : str
        The dyno file fitted and its SHA-256.
    path : str
        Where the map was read from ("" when built in memory).
    travel_bump, travel_rebound : float or None
        The damper's travel from its static length to its bump stop and to full extension [m,
        at the damper]: ``clicks`` puts the car's stops there (where the model has them).
    """

    law: str
    parameters: tuple
    units: tuple
    setting_names: tuple
    axes: tuple
    continuous: tuple
    table: np.ndarray
    rms_N: np.ndarray
    records: tuple = ()
    data: str = ""
    data_sha256: str = ""
    path: str = ""
    travel_bump: float | None = None
    travel_rebound: float | None = None

    @property
    def where(self) -> str:
        return f"damper map '{self.path}'" if self.path else "damper map"

    @property
    def grid(self) -> list[tuple]:
        """Every setting (a tuple of values), row-major."""
        return list(itertools.product(*self.axes))

    def label(self, setting) -> str:
        """``bump_click=2, rebound_click=3`` for a setting (a tuple in :attr:`setting_names` order)."""
        return ", ".join(f"{n}={setting_text(v)}" for n, v in zip(self.setting_names, setting)) or "the damper"

    def values(self, setting, relaxed: bool = False) -> dict:
        """The law's parameters [SI] at a setting.

        Parameters
        ----------
        setting : tuple or dict
            The setting: a tuple in :attr:`setting_names` order, or a dict of them.
        relaxed : bool
            Interpolate between the clicks of a detent adjuster too (the clicks search's
            continuous relaxation).

        Raises
        ------
        InputDataError
            A setting outside the measured range, between clicks of a detent adjuster
            (unless ``relaxed``), or a missing or unknown setting name.
        """
        s = self._tuple(setting)
        idx = []
        for name, a, cont, x in zip(self.setting_names, self.axes, self.continuous, s):
            if not a[0] - 1e-9 <= x <= a[-1] + 1e-9:
                raise InputDataError(f"{self.where}: {name} = {setting_text(x)} is outside the measured "
                                     f"{setting_text(a[0])}..{setting_text(a[-1])}")
            hit = [i for i, y in enumerate(a) if abs(x - y) <= 1e-9 * max(1.0, abs(y))]
            if hit:
                idx.append(hit[0])
            elif not (cont or relaxed):
                raise InputDataError(f"{self.where}: {name} = {setting_text(x)} lies between clicks; {name} is a detent "
                                     f"adjuster ({', '.join(setting_text(y) for y in a)}), so nothing lies between its "
                                     f"values")
            else:
                idx.append(None)
        if all(i is not None for i in idx):
            return dict(zip(self.parameters, (float(x) for x in self.table[tuple(idx)])))
        return dict(zip(self.parameters, (float(x) for x in self._interpolated(s))))

    def _tuple(self, setting) -> tuple:
        if isinstance(setting, dict):
            unknown = sorted(set(setting) - set(self.setting_names))
            missing = [n for n in self.setting_names if n not in setting]
            if unknown or missing:
                raise InputDataError(f"{self.where}: setting {setting}: "
                                     f"{'unknown ' + ', '.join(unknown) if unknown else 'missing ' + ', '.join(missing)}"
                                     f"; its settings are {', '.join(self.setting_names) or 'none'}")
            return tuple(float(setting[n]) for n in self.setting_names)
        s = tuple(float(x) for x in setting)
        if len(s) != len(self.setting_names):
            raise InputDataError(f"{self.where}: a setting has {len(self.setting_names)} values "
                                 f"({', '.join(self.setting_names)}), got {len(s)}")
        return s

    def _interpolated(self, s: tuple) -> np.ndarray:
        from scipy.interpolate import RegularGridInterpolator

        live = [i for i, a in enumerate(self.axes) if len(a) > 1]
        idx = tuple(slice(None) if i in live else 0 for i in range(len(self.axes)))
        method = "cubic" if all(len(self.axes[i]) >= 4 for i in live) else "linear"
        rgi = RegularGridInterpolator([np.asarray(self.axes[i]) for i in live], self.table[idx], method=method)
        return rgi([[s[i] for i in live]])[0]

    def to_toml(self) -> str:
        """The map as a TOML file's text."""
        def arr(xs):
            return "[" + ", ".join(_toml_value(x) for x in xs) + "]"

        lines = ["# a damper map: an adjustable damper's law parameters at every setting (damper-casadi dyno import)",
                 "[map]", f'law = "{self.law}"', f"parameters = {arr(self.parameters)}", f"units = {arr(self.units)}",
                 f"settings = {arr(self.setting_names)}", f"continuous = {arr(self.continuous)}",
                 f'convention = "{CONVENTION}"', f"data = {_toml_value(self.data)}",
                 f'data_sha256 = "{self.data_sha256}"']
        lines += [f"{k} = {_toml_value(v)}" for k, v in (("travel_bump_m", self.travel_bump),
                                                          ("travel_rebound_m", self.travel_rebound)) if v is not None]
        for i, setting in enumerate(self.grid):  # the table's values; a fit's residuals beside them
            idx = np.unravel_index(i, self.rms_N.shape) if self.axes else ()
            rec = {**(self.records[i] if i < len(self.records) else {}), "setting": [plain_number(x) for x in setting],
                   "values": [float(x) for x in self.table[idx]]}
            lines += ["", "[[point]]"] + [f"{k} = {arr(v) if isinstance(v, (list, tuple)) else _toml_value(v)}"
                                          for k, v in rec.items() if v is not None]
        return "\n".join(lines) + "\n"

    def write(self, path: str | Path) -> Path:
        """Write the map to ``path`` (atomically: never half-written).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path"""
        from damper_casadi.textfile import atomic_output

        path = Path(path)
        with atomic_output(path, "damper map", InputDataError) as tmp:
            Path(tmp).write_text(self.to_toml(), encoding="utf-8")
        return path



def _toml_value(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    s = str(x).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{s}"'


def map_from_fits(data, fits: list, travel: tuple | None = None) -> DamperMap:
    """The damper map of a dyno file's fitted settings.

    Parameters
    ----------
    data : DynoData
    fits : list of LawFit
        One per setting, in ``data.settings`` order (:func:`~damper_casadi.dyno.lawfit.fit_settings`).
    travel : tuple of float, optional
        The damper's travel (bump, rebound) [m] to its stops.

    Returns
    -------
    DamperMap"""
    from damper_casadi.dyno.lawfit import KIND_UNITS, law_functions

    law = fits[0].law
    names, kinds, _, _ = law_functions(law)
    shape = tuple(len(a) for a in data.axes)
    table = np.array([[f.values[n] for n in names] for f in fits]).reshape(*shape, len(names))
    rms = np.array([f.rms_N for f in fits]).reshape(shape)
    records = tuple({"setting": [plain_number(x) for x in s.setting], "values": [f.values[n] for n in names],
                     "rms_N": f.rms_N, "worst_N": f.worst["residual_N"], "worst_velocity_m_s": f.worst["velocity_m_s"],
                     "points": f.points, "hysteresis_N": s.hysteresis_N}
                    for s, f in zip(data.settings, fits))
    return DamperMap(law, names, tuple(KIND_UNITS[k] for k in kinds), data.setting_names, data.axes, data.continuous,
                     table, rms, records, Path(data.path).name, data.digest, "", *(travel or (None, None)))



def read_map(path: str | Path) -> DamperMap:
    """Read a damper map file.

    Parameters
    ----------
    path : str or Path
        A map written by ``dyno import --map`` or :meth:`DamperMap.write`.

    Raises
    ------
    InputDataError
        Naming the file and key: a missing or unknown key, a law that is not a bundled one,
        parameters that are not the law's, points that do not form the settings' grid.
    """
    from damper_casadi.dyno.lawfit import law_functions, law_names
    from damper_casadi.textfile import check_keys, read_toml

    where = f"damper map '{path}'"
    doc = read_toml(path, "damper map", InputDataError)
    check_keys(doc, ("map", "point"), where, InputDataError, "table(s)")
    m = doc.get("map")
    if not isinstance(m, dict):
        raise InputDataError(f"{where}: no [map] table (law, parameters, units, settings, continuous)")
    check_keys(m, MAP_KEYS, f"{where}, [map]", InputDataError)
    law = m.get("law")
    if law not in law_names():
        raise InputDataError(f"{where}: [map] law = {law!r}; allowed: {', '.join(law_names())}")
    names = tuple(law_functions(law)[0])
    if tuple(m.get("parameters", ())) != names:
        raise InputDataError(f"{where}: [map] parameters = {m.get('parameters')}; the {law} law's are "
                             f"{list(names)}")
    settings = tuple(str(s) for s in m.get("settings", ()))
    continuous = tuple(bool(c) for c in m.get("continuous", [False] * len(settings)))
    if len(continuous) != len(settings):
        raise InputDataError(f"{where}: [map] continuous has {len(continuous)} entries for {len(settings)} settings")
    points = doc.get("point") or []
    recs = [_point(p, i, where, len(settings), len(names)) for i, p in enumerate(points, 1)]
    if not recs:
        raise InputDataError(f"{where}: no [[point]] tables (one per setting)")
    axes = tuple(tuple(sorted({r["setting"][i] for r in recs})) for i in range(len(settings)))
    by = {tuple(r["setting"]): r for r in recs}
    grid = list(itertools.product(*axes))
    gaps = [g for g in grid if g not in by]
    if gaps or len(by) != len(recs):
        raise InputDataError(f"{where}: the points do not form a grid of the settings "
                             f"({len(gaps)} combination(s) missing, e.g. {list(gaps[0]) if gaps else 'a duplicate'})")
    table = np.array([by[g]["values"] for g in grid], dtype=float).reshape(*(len(a) for a in axes), len(names))
    rms = np.array([by[g].get("rms_N", math.nan) for g in grid], dtype=float).reshape(tuple(len(a) for a in axes))
    travel = []
    for k in ("travel_bump_m", "travel_rebound_m"):
        x = m.get(k)
        if x is not None and (isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0):
            raise InputDataError(f"{where}: [map] {k} = {x!r}; a travel in metres above zero")
        travel.append(None if x is None else float(x))
    return DamperMap(law, names, tuple(m.get("units", ())), settings, axes, continuous, table, rms,
                     tuple(by[g] for g in grid), str(m.get("data", "")), str(m.get("data_sha256", "")), str(path),
                     *travel)


def _point(p, i: int, where: str, ns: int, nv: int) -> dict:
    w = f"{where}, [[point]] {i}"
    if not isinstance(p, dict):
        raise InputDataError(f"{w}: not a table")
    from damper_casadi.textfile import check_keys

    check_keys(p, POINT_KEYS, w, InputDataError)
    s, v = p.get("setting"), p.get("values")
    if not isinstance(s, list) or len(s) != ns or not isinstance(v, list) or len(v) != nv:
        raise InputDataError(f"{w}: needs setting (a list of {ns}) and values (a list of {nv})")
    try:
        s = [float(x) for x in s]
        v = [float(x) for x in v]
    except (TypeError, ValueError):
        raise InputDataError(f"{w}: setting and values must be numbers") from None
    if not all(math.isfinite(x) for x in s + v):
        raise InputDataError(f"{w}: setting and values must be finite numbers")
    return {**p, "setting": tuple(s), "values": v}
