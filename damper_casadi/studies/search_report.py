"""Topology search, the report: the ranked table, the winner's model and parameter files,
the gain and response plots, and the screen at several values of a fixed parameter; see
:mod:`damper_casadi.studies.topology_search`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.lap import write_atomic
from damper_casadi.studies.search_file import MEASURES, SearchError, SearchSpec, _option_value
from damper_casadi.studies.search_screen import CONVERGED, _fmt, _lap_options, _linear_options, candidate_model
from damper_casadi.textfile import finite_json

# --- ranked and explained ------------------------------------------------------------------


def format_report(report: dict) -> str:
    unit = report["measure_unit"]
    lines = [f"search {report['search']}: {report['measure_label']} [{unit}] on ISO 8608 class "
             f"{report['road_class']} at {report['speed_m_s']:g} m/s (linear screen; strut nodes "
             f"{report['node_mass_kg']:g} kg)",
             f"  {'rank':>4}  {'network':<28} {'value':>11} {'gain %':>8}  {'status':<14} values"]
    for r in report["screen"]:
        vals = ", ".join(f"{k}={_fmt(v)} {r['units'].get(k, '')}".strip() + (f" (at {r['at_bound'][k]} bound)"
                         if k in r.get("at_bound", {}) else "") for k, v in r["params"].items())
        lines.append(f"  {r['screen_rank']:>4}  {r['network']:<28} {r['value']:>11.5g} {r['gain_pct']:>8.2f}  "
                     f"{r['status'][:14]:<14} {vals}")
        if r.get("stability_limit"):
            lines.append(f"  {'':>4}  {'':<28} at the stability limit: {r['stability_limit']} (beyond it the "
                         "measure is undefined)")
        if r.get("modes") and (r["screen_rank"] <= 3 or r["conventional"]):
            lines.append(f"  {'':>4}  {'':<28} modes: " + ", ".join(f"{m['label']} {m['f_hz']:.3g} Hz"
                                                                   for m in r["modes"]))
        if r.get("in_effect") and r["screen_rank"] <= 3:
            lines.append(f"  {'':>4}  {'':<28} in effect " + ", ".join(
                (f"{k}: " if k != "strut" else "") + v for k, v in r["in_effect"].items())
                + " (its elements on a bound: a damper or spring on the upper one rigid, an inerter at 0 absent)")
        b = r.get("bands")
        if b and not b.get("error"):
            def bands(key):
                return ", ".join(f"{lo:.3g}-{hi:.3g} Hz ({100 * sh:.0f} %)" for lo, hi, sh in b[key]) or "nowhere"
            lines.append(f"  {'':>4}  {'':<28} wins {bands('wins')}; loses {bands('loses')} (share of the "
                         "spectrum's change)")
    act = (report.get("bounds") or {}).get("active") or {}
    if act.get("error"):
        lines.append(f"  bound  active: not computed ({act['error']})")
    elif act:
        forces = ", ".join(f"{k} {v:.4g} N" for k, v in act["force_rms_N"].items())
        lines.append(f"  bound  {'active (H2 full-state feedback)':<28} {act['value']:>11.5g} {act['gain_pct']:>8.2f}  "
                     f"RMS force {forces} (the conventional damper's), rho {act['rho']:.3g} {act['rho_unit']}")
        lines.append(f"  {'':>4}  the best passive strut ({act['best_passive']}) reaches "
                     f"{act['best_passive_share_pct']:.0f} % of the active gain")
    semi = (report.get("bounds") or {}).get("semi_active") or {}
    if semi.get("error"):
        lines.append(f"  bound  semi-active: not computed ({semi['error']})")
    elif semi:
        lines.append(f"  bound  {'semi-active (skyhook)':<28} {semi['value']:>11.5g} {semi['gain_pct']:>8.2f}  "
                     f"c_sky {_fmt(semi['c_sky'])}, c_ground {_fmt(semi['c_ground'])} N*s/m, dissipative within "
                     f"{_fmt(semi['damping_bounds'][0])}-{_fmt(semi['damping_bounds'][1])} N*s/m (simulated "
                     f"{semi['seconds']:g} s of road; the conventional there {semi['conventional_simulated']:.5g})")
    lap = report.get("lap")
    if lap:
        lines.append(f"lap fits ({'quick lap of ' if lap['quick'] else ''}problem {Path(str(lap['problem'])).stem}): "
                     f"{lap['objective_label']} [{lap['objective_unit']}]")
        if lap.get("box"):
            lines.append("  every candidate in one box: " + "; ".join(
                f"{k.replace('_', ' ')} {_fmt(b['lower'])} to {_fmt(b['upper'])} {b['unit']} ({b['from']})"
                for k, b in lap["box"].items()))
        lines.append(f"  {'rank':>4}  {'network':<28} {'value':>11} {'gain %':>8}  {'status':<26} values")
        for r in lap["rows"]:
            vals = ", ".join(f"{k}={_fmt(v)} {r.get('units', {}).get(k, '')}".strip() +
                             (f" (at {r['at_bound'][k]} bound)" if k in r.get("at_bound", {}) else "")
                             for k, v in r.get("params", {}).items())
            held = ", ".join(f"{k}={_fmt(v)}" for k, v in r.get("held", {}).items())
            if held:
                vals += f"; held at the screen's {held}"
            lines.append(f"  {r['rank']:>4}  {r['network']:<28} {r['objective']:>11.5g} {r['gain_pct']:>8.2f}  "
                         f"{r['status']:<26} {vals or r.get('error', '')}")
    if report.get("winner"):
        w = report["winner"]
        lines.append(f"winner: {w['network']} ({w['stage']}); its model file {w['model_file']} and values "
                     f"{w['params_file']}")
    return "\n".join(lines)


def winner_of(report: dict) -> tuple[dict, str] | None:
    lap = report.get("lap")
    if lap and any(r.get("success") for r in lap["rows"]):
        return next(r for r in lap["rows"] if r.get("success")), "lap fit"
    ok = [r for r in report["screen"] if math.isfinite(r["value"])]
    return (ok[0], "linear screen") if ok else None


def write_winner(spec: SearchSpec, report: dict, folder: Path) -> dict | None:
    """The winner as a model file and a parameter file (``modes``, ``solve`` and ``export-c``
    take them as any user model)."""
    from damper_casadi.catalog import resolve_model

    got = winner_of(report)
    if got is None:
        return None
    row, stage = got
    cands = {c.label: c for c in spec.candidates()}
    cand = cands[row["network"]]
    src = resolve_model(spec.model)
    damper, extra = "linear", _linear_options(spec) or {}
    if stage == "lap fit":
        from damper_casadi.fit.problem_file import load_problem_spec

        damper, extra = _lap_options(load_problem_spec(spec.problem))
    model, opts = candidate_model(spec, cand, damper=damper, extra_options=extra,
                                  start={**row.get("held", {}), **row["params"]})
    name = f"{spec.name}_winner"
    base_specs = dict(src.parameters)
    new_specs = {k: v for k, v in model.specs.items() if k not in base_specs}
    ref = repr(src.ref) if src.bundled else repr(str(src.path))
    folder.mkdir(parents=True, exist_ok=True)
    py = folder / f"{name}.py"
    toml = folder / f"{name}.toml"
    spec_lines = "".join(f"    {k!r}: ParamSpec({k!r}, {v.kind!r}, {v.description!r}, {v.bound!r}),\n"
                         for k, v in new_specs.items())
    text = f'''"""The winner of topology search '{spec.name}' ({stage}): {row["network"]}.

Written by ``damper-casadi search``: the base model {src.ref} with the options below. Load it
with its parameter file: ``damper-casadi modes {py.name} --params {toml.name}``.
"""

import dataclasses

from damper_casadi.catalog import resolve_model
from damper_casadi.params import ParamSpec

NAME = {name!r}
DESCRIPTION = {f"{src.name} with {row['network']} (search {spec.name})"!r}
OPTIONS = {opts!r}
_BASE = resolve_model({ref})
PARAMETERS = {{
    **_BASE.parameters,
{spec_lines}}}


def build():
    return dataclasses.replace(_BASE.make_topology(**OPTIONS), name=NAME)
'''
    values = dict(model.values)
    lines = [f"# Values of the winner of search '{spec.name}' ({stage}), SI.", "[set]", f"name = {name!r}",
             'convention = "si"', f"description = {('winner of search ' + spec.name)!r}", "", f"[{name}]"]
    for k in sorted(values):
        unit = model.unit(k)
        lines.append(f"{k} = \"{values[k]!r} {unit}\"" if unit not in ("", "1") else f"{k} = {values[k]!r}")
    write_atomic(py, text)
    write_atomic(toml, "\n".join(lines) + "\n")
    return {"network": row["network"], "stage": stage, "model_file": str(py), "params_file": str(toml)}


def write_outputs(spec: SearchSpec, report: dict, out_dir) -> list[str]:
    """``<name>_search.json``, ``_screen.csv``, ``_lap.csv``, ``_gains.png``,
    ``_response.png``, ``_spectra.png`` and the winner's files in ``winner/``."""
    import csv
    import io

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    w = write_winner(spec, report, out / "winner")
    report["winner"] = w

    def table(name, rows, label, rank, value):
        """A ranked table as CSV: rank, network, value, gain, status, every value with its unit."""
        buf = io.StringIO()
        names = sorted({k for r in rows for k in r.get("params", {})})
        wr = csv.writer(buf)
        wr.writerow(["rank", "network", label, "gain_pct", "status",
                     *[f"{n} [{next((r['units'][n] for r in rows if n in r.get('units', {})), '')}]" for n in names]])
        for r in rows:
            wr.writerow([r[rank], r["network"], r[value], r["gain_pct"], r["status"],
                         *[r.get("params", {}).get(n, "") for n in names]])
        write_atomic(out / name, buf.getvalue())
        files.append(name)

    table(f"{spec.name}_screen.csv", report["screen"], f"{spec.measure} [{MEASURES[spec.measure][1]}]",
          "screen_rank", "value")
    if report.get("lap"):
        lap = report["lap"]
        table(f"{spec.name}_lap.csv", lap["rows"], f"{lap['objective_label']} [{lap['objective_unit']}]", "rank",
              "objective")
    plot_gains(report, out / f"{spec.name}_gains.png")
    files.append(f"{spec.name}_gains.png")
    try:
        plot_responses(spec, report, out / f"{spec.name}_response.png")
        files.append(f"{spec.name}_response.png")
    except DamperCasadiError as e:  # a model without the response outputs: say so, keep the rest
        report["response_plot_error"] = str(e)
    try:
        plot_spectra(spec, report, out / f"{spec.name}_spectra.png")
        files.append(f"{spec.name}_spectra.png")
    except DamperCasadiError as e:
        report["spectra_plot_error"] = str(e)
    if w:
        files += [str(Path("winner") / Path(w["model_file"]).name), str(Path("winner") / Path(w["params_file"]).name)]
    report["files"] = files
    write_atomic(out / f"{spec.name}_search.json", json.dumps(finite_json(report), indent=2, default=str))
    files.insert(0, f"{spec.name}_search.json")
    return files


def plot_gains(report: dict, path: Path) -> None:
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    panels = [("linear screen: " + report["measure_label"], report["screen"], "gain_pct")]
    if report.get("lap"):
        panels.append((f"lap fit: {report['lap']['objective_label']}", report["lap"]["rows"], "gain_pct"))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 0.35 * len(report["screen"]) + 1.8),
                             squeeze=False)
    for i, (ax, (title, rows, key)) in enumerate(zip(axes[0], panels)):
        rows = [r for r in rows if r.get(key) is not None and math.isfinite(r.get(key, float("nan")))]
        labels = [r["network"] for r in rows][::-1]
        gains = [r[key] for r in rows][::-1]
        ax.barh(labels, gains, color=["tab:green" if g > 0 else "tab:red" for g in gains])
        ax.axvline(0, color="k", lw=0.8)
        act = (report.get("bounds") or {}).get("active") or {}
        if i == 0 and "gain_pct" in act:  # the screen's panel: the bound it is measured against
            ax.axvline(act["gain_pct"], color="tab:blue", ls="--", lw=1.2,
                       label=f"active bound (H2 full-state feedback, same RMS force): {act['gain_pct']:+.1f} %")
            semi = (report.get("bounds") or {}).get("semi_active") or {}
            if "gain_pct" in semi:
                ax.axvline(semi["gain_pct"], color="tab:purple", ls=":", lw=1.4,
                           label=f"semi-active bound (skyhook-groundhook): {semi['gain_pct']:+.1f} %")
            ax.legend(fontsize=8, loc="lower right")
        ax.set_xlabel("gain over the conventional strut [%]")
        ax.set_title(title, fontsize=10)
    fig.suptitle(f"search {report['search']}", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_responses(spec: SearchSpec, report: dict, path: Path, few: int = 3) -> None:
    """|H(f)| of body acceleration and dynamic tyre load (the first tyre) per unit road height
    at the first road input, for the conventional strut and the best ``few`` candidates at their
    screen optima: from each candidate's screen (its linear car, reduced where the strut has
    ideal or velocity-only nodes)."""
    from damper_casadi.plotting import _plt, save_figure
    from damper_casadi.studies.search_screen import response_to_road, screen_values

    plt = _plt()
    linear, values = screen_values(spec)
    cands = {c.label: c for c in spec.candidates()}
    rows = [r for r in report["screen"] if r["conventional"]] + \
        [r for r in report["screen"] if not r["conventional"] and math.isfinite(r["value"])][:few]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    f = np.logspace(-1, 2, 300)
    drawn = 0
    for r in rows:
        style = dict(lw=2.2, color="k") if r["conventional"] else dict(lw=1.4)
        for ax, measure in zip(axes, ("comfort", "road_holding")):
            try:
                H = response_to_road(spec, cands[r["network"]], r["params"], measure, f, linear, values)
            except SearchError:   # a car without a heave coordinate, or without tyres
                continue
            ax.loglog(f, np.abs(H), label=r["network"], **style)
            drawn += 1
    if not drawn:
        plt.close(fig)
        raise SearchError(f"search {report['search']}: the car has neither a heave coordinate nor tyres to draw")
    axes[0].set_title("body acceleration per road height [(m/s^2)/m]", fontsize=10)
    axes[1].set_title("dynamic tyre load per road height [N/m]", fontsize=10)
    for ax in axes:
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"search {report['search']}: the best networks at their screen optima against the conventional "
                 "strut", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_spectra(spec: SearchSpec, report: dict, path: Path, few: int = 3) -> None:
    """The screen's measure as a power spectral density on the random road: the conventional
    strut, the best ``few`` candidates at their screen optima and the active bound (the
    closed loop of the H2 feedback; the semi-active bound is a simulated nonlinear loop and
    has no spectrum of this kind). The area under each curve is its mean square."""
    from damper_casadi.plotting import _plt, save_figure
    from damper_casadi.studies.search_bounds import active_spectrum
    from damper_casadi.studies.search_screen import BAND_FREQUENCIES, _spectrum, screen_values

    plt = _plt()
    linear, values = screen_values(spec)
    cands = {c.label: c for c in spec.candidates()}
    rows = [r for r in report["screen"] if r["conventional"]] + \
        [r for r in report["screen"] if not r["conventional"] and math.isfinite(r["value"])][:few]
    fig, ax = plt.subplots(figsize=(8, 4.4))
    f = BAND_FREQUENCIES
    unit = report["measure_unit"]
    for r in rows:
        S = _spectrum(spec, cands[r["network"]], r["params"], linear, values)
        style = dict(lw=2.2, color="k") if r["conventional"] else dict(lw=1.4)
        ax.loglog(f, S, label=f"{r['network']} (RMS {r['value']:.4g} {unit})", **style)
    act = (report.get("bounds") or {}).get("active") or {}
    if act.get("rho"):
        ax.loglog(f, active_spectrum(spec, report["screen"], act["rho"]), "--", color="tab:red", lw=1.6,
                  label=f"bound: active, H2 feedback (RMS {act['value']:.4g} {unit})")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"{report['measure_label']}: PSD [({unit})^2/Hz]", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"search {report['search']}: where each strut wins (ISO 8608 class {report['road_class']}, "
                 f"{report['speed_m_s']:g} m/s)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


# --- the screen at several values of a fixed parameter ---------------------------------------


def parse_points(spec: SearchSpec, items) -> list[dict]:
    """``["k=10 kN/m", "k=40 kN/m", ...]`` (the command line's ``--at``) as points
    ``[{"k": 10000.0}, ...]`` in SI; each item is one point. A name that is not a parameter of
    the search's model, or a value of the wrong kind, is an error naming it."""
    from damper_casadi.catalog import resolve_model
    from damper_casadi.fit.problem_file import split_assignment

    specs = dict(resolve_model(spec.model).parameters)
    points = []
    for item in items or ():
        name, raw = split_assignment(item, "--at", 'k="40 kN/m"', SearchError)
        points.append({name: _option_value("--at", name, raw, specs, spec.model)})
    return points


def screen_at_report(spec: SearchSpec, points: list[dict], rows_at: list[list[dict]]) -> dict:
    """One row per network with its value, gain and status at each point (the order of the
    first point's ranking), for tables, CSV and the plot."""
    order = [r["network"] for r in rows_at[0]]
    table = []
    for net in order:
        cells = [next(r for r in rows if r["network"] == net) for rows in rows_at]
        table.append({"network": net, "conventional": cells[0]["conventional"],
                      "at": [{"value": c["value"], "gain_pct": c["gain_pct"], "status": c["status"],
                              "params": c["params"], "rank": c["screen_rank"]} for c in cells]})
    return {"search": spec.name, "measure": spec.measure, "measure_label": spec.measure_label, "weighting": spec.weighting,
            "measure_unit": MEASURES[spec.measure][1], "road_class": spec.road_class, "speed_m_s": spec.speed,
            "points": points, "networks": table}


def _point_label(point: dict, units: dict) -> str:
    """``k = 40 kN/m``: forces, stiffnesses and dampings of a thousand or more in kilo-units."""
    def one(v: float, unit: str) -> str:
        if unit.startswith("N") and abs(v) >= 1e3:
            return f"{v / 1e3:.4g} k{unit}"
        return f"{v:.4g} {unit}".strip()

    return ", ".join(f"{k} = {one(v, units.get(k, ''))}" for k, v in point.items())


def format_screen_at(report: dict, units: dict) -> str:
    pts = [_point_label(p, units) for p in report["points"]]
    width = max(16, *(len(p) for p in pts))
    lines = [f"search {report['search']}: {report['measure_label']} [{report['measure_unit']}] on ISO 8608 class "
             f"{report['road_class']} at {report['speed_m_s']:g} m/s, linear screen at each point (gain over the "
             "conventional strut)",
             f"  {'network':<24} " + " ".join(f"{p:>{width}}" for p in pts)]
    for row in report["networks"]:
        cells = []
        for c in row["at"]:
            txt = f"{c['value']:.4f} ({c['gain_pct']:+.1f} %)" if math.isfinite(c["value"]) else "unstable"
            cells.append(f"{txt + ('' if c['status'] in CONVERGED else ' *'):>{width}}")
        lines.append(f"  {row['network']:<24} " + " ".join(cells))
    if any(c["status"] not in CONVERGED for row in report["networks"] for c in row["at"]):
        lines.append("  (* not optimal: see the JSON's status)")
    return "\n".join(lines)


def write_screen_at(spec: SearchSpec, report: dict, units: dict, out_dir) -> list[str]:
    """``<name>_screen_at.csv`` (a row per network and point: value, gain, status, the
    candidate's values) and ``<name>_screen_at.png`` (gain against the point's value)."""
    import csv
    import io

    from damper_casadi.plotting import _plt, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = sorted({k for p in report["points"] for k in p})
    params = sorted({k for row in report["networks"] for c in row["at"] for k in c["params"]})
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(["network", *[f"{n} [{units.get(n, '')}]" for n in names],
                 f"{spec.measure} [{MEASURES[spec.measure][1]}]", "gain_pct", "rank", "status",
                 *[f"{n} [{units.get(n, '')}]" for n in params]])
    for row in report["networks"]:
        for p, c in zip(report["points"], row["at"]):
            wr.writerow([row["network"], *[p.get(n, "") for n in names], c["value"], c["gain_pct"], c["rank"],
                         c["status"], *[c["params"].get(n, "") for n in params]])
    csv_name = f"{spec.name}_screen_at.csv"
    write_atomic(out / csv_name, buf.getvalue())
    files = [csv_name]
    if len(names) == 1:
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        xs = [p[names[0]] for p in report["points"]]
        for row in report["networks"]:
            if row["conventional"]:
                continue
            ys = [c["gain_pct"] if math.isfinite(c["gain_pct"]) else float("nan") for c in row["at"]]
            ax.plot(xs, ys, "o-", label=row["network"])
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(f"{names[0]} [{units.get(names[0], '')}]")
        ax.set_ylabel(f"gain over the conventional strut [%]\n({report['measure_label']})")
        ax.set_title(f"{spec.name}: linear screen at each {names[0]}")
        ax.legend(fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
        png = f"{spec.name}_screen_at.png"
        save_figure(fig, out / png)
        plt.close(fig)
        files.append(png)
    return files
