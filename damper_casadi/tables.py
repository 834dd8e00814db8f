"""Results as pandas DataFrames, for the tools engineers already use (pandas is an optional
extra: ``pip install 'damper-casadi[tables]'``; the core does not import it).

:func:`to_dataframe` takes what the library returns and gives one table:

- a :class:`~damper_casadi.fit.result.FitResult` or a :class:`~damper_casadi.simulate.Trajectory`:
  the lap's samples, indexed by ``t [s]``, a column per state, output and input with its unit
  in the name (``zlf [m]``, ``dW [N]``, ``input.ay [m/s^2]``);
- a :class:`~damper_casadi.inputs.lap.Lap`: its channels, indexed by ``time [s]``;
- a :class:`~damper_casadi.studies.multistart.MultiStartResult`: a row per start (its start and
  end parameters as ``start.<name>`` and ``params.<name>``, objective, status, iterations);
- the summary of a design sweep (``run_sweep``), a Pareto front (``run_pareto``) or a topology
  search (``run_search``): a row per point or candidate, nested tables flattened to dotted
  columns (``params.c1f``).
"""

from __future__ import annotations


def _pandas():
    from damper_casadi.inputs.lap import _pandas as need

    return need("damper_casadi.tables.to_dataframe")


def to_dataframe(obj):
    """One of the library's results as a pandas DataFrame (see the module's list).

    Parameters
    ----------
    obj : FitResult, Trajectory, Lap, MultiStartResult or dict
        The result; a dict is the summary a sweep or Pareto front returns (its ``rows``), the
        search command's JSON (``candidates``) or ``run_search``'s report (a row per screened
        network, its lap fit beside it).

    Returns
    -------
    pandas.DataFrame
    """
    from damper_casadi.errors import DamperCasadiError
    from damper_casadi.fit.result import FitResult
    from damper_casadi.inputs.lap import Lap
    from damper_casadi.simulate import Trajectory
    from damper_casadi.studies.multistart import MultiStartResult

    pd = _pandas()
    if isinstance(obj, FitResult):
        if obj.trajectory is None:
            raise DamperCasadiError(f"fit '{obj.problem}' kept no trajectory to tabulate")
        return obj.trajectory.to_dataframe()
    if isinstance(obj, (Trajectory, Lap)):
        return obj.to_dataframe()
    if isinstance(obj, MultiStartResult):
        rows = []
        for i, r in enumerate(obj.starts):
            row = {"start": i, **{f"start.{k}": v for k, v in (r.get("initial_params") or {}).items()},
                   **{f"params.{k}": v for k, v in (r.get("params") or {}).items()}}
            row.update({k: r.get(k) for k in ("objective", "status", "iterations", "wall_s", "error")})
            if "screened_into" in r:
                row["screened_into"] = r["screened_into"]
            rows.append(row)
        df = pd.DataFrame(rows).set_index("start") if rows else pd.DataFrame()
        df.attrs.update({"problem": obj.problem, "seed": obj.seed})
        return df
    if isinstance(obj, dict) and isinstance(obj.get("screen"), list):
        return _search_frame(pd, obj)
    if isinstance(obj, dict):
        for key in ("rows", "candidates"):
            if isinstance(obj.get(key), list):
                df = pd.json_normalize(obj[key])
                df.attrs.update({k: v for k, v in obj.items() if isinstance(v, (str, int, float, bool))})
                return df
        raise DamperCasadiError(f"to_dataframe: a dict with 'rows' (a sweep's or Pareto front's summary) or "
                                f"'candidates' (a search's) is tabulated; this one has {', '.join(map(str, obj)) or 'no keys'}")
    raise DamperCasadiError(f"to_dataframe: {type(obj).__name__} is not a result the library tabulates (FitResult, "
                            f"Trajectory, Lap, MultiStartResult, or a sweep's, Pareto front's or search's summary)")


def _search_frame(pd, report: dict):
    """A topology search's report (``run_search``): a row per screened network, its lap fit's
    columns (``lap.objective``, ``lap.rank``, ``lap.gain_pct``, ``lap.params.<name>``, ...)
    beside it where the network was fitted on the lap."""
    lap = {r.get("network"): r for r in ((report.get("lap") or {}).get("rows") or [])}
    rows = []
    for r in report["screen"]:
        row = dict(r)
        fit = lap.get(r.get("network"))
        if fit is not None:
            row["lap"] = {k: v for k, v in fit.items() if k not in ("network", "key")}
        rows.append(row)
    df = pd.json_normalize(rows)
    df.attrs.update({k: v for k, v in report.items() if isinstance(v, (str, int, float, bool))})
    return df
