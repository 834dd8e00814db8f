"""Results side by side: ``damper-casadi compare A.json B.json [...]``.

Each result file is read as a :class:`~damper_casadi.fit.result.FitResult`; the comparison lists
their fitted parameters, objectives and terms, the modes they share (by label: frequency and
damping ratio at the low-speed slopes) and what differs in the specs they were fitted with, and
draws their damper curves in one figure. Results of different models are compared on what they
share, and the comparison says what they do not.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError

#: spec fields a comparison does not list as differences (where the files are, not what was fitted)
QUIET = ("path", "digests", "format")


def load_results(paths) -> list:
    """The result files as FitResults (each named by its path in an error)."""
    from damper_casadi.fit.result import FitResult
    from damper_casadi.textfile import read_json

    if len(paths) < 2:
        raise DamperCasadiError("compare: give at least two result files")
    return [FitResult.from_dict(read_json(Path(p), "result file", DamperCasadiError), f"result file '{p}'")
            for p in paths]


def comparison(results, names) -> dict:
    """What :func:`format_comparison` prints and ``--json`` writes: per result its model,
    status and objective; the parameters, terms and modes side by side; the spec differences."""
    params = _union(r.params for r in results)
    terms = _union(r.terms for r in results)
    models = sorted({r.model for r in results})
    return {
        "results": [{"file": n, "problem": r.problem, "model": r.model, "status": r.status,
                     "objective": r.objective, "objective_label": r.objective_output,
                     "objective_unit": r.objective_unit} for n, r in zip(names, results)],
        "models_differ": len(models) > 1,
        "parameters": {k: [r.params.get(k, r.fixed.get(k)) for r in results] for k in params},
        "units": {k: next((_unit(r, k) for r in results if k in r.kinds), "") for k in params},
        "terms": {k: [r.terms.get(k) for r in results] for k in terms},
        "term_units": {k: next((r.term_units.get(k, "") for r in results if k in r.term_units), "") for k in terms},
        "modes": _modes(results),
        "spec_differences": _spec_differences(results),
    }


def _union(dicts) -> list:
    out: list = []
    for d in dicts:
        out += [k for k in d if k not in out]
    return out


def _unit(result, name: str) -> str:
    from damper_casadi.params import KINDS

    kind = result.kinds.get(name, "unspecified")
    return KINDS[kind][1] if kind in KINDS else ""  # the SI unit the result's values are in


def _modes(results) -> dict:
    """Mode label -> [(frequency [Hz], damping ratio at the low-speed slopes) or None per result]."""
    labels = _union([m["label"] for m in (r.modes or {}).get("modes") or []] for r in results)
    out = {}
    for lab in labels:
        row = []
        for r in results:
            m = next((m for m in (r.modes or {}).get("modes") or [] if m["label"] == lab), None)
            row.append(None if m is None else (m["freq_hz"], m.get("damping_ratio_low_speed")))
        out[lab] = row
    return out


def _flatten(d, prefix: str = "") -> dict:
    out = {}
    for k, v in (d or {}).items():
        if k in QUIET and not prefix:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, dict):  # (an empty table has no keys to differ in)
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _spec_differences(results) -> dict:
    """Spec key -> the value in each result, for the keys whose values differ (a result without a
    spec counts as one without every key)."""
    flat = [_flatten(r.spec) for r in results]
    keys = _union(flat)
    return {k: [f.get(k) for f in flat] for k in keys if len({repr(f.get(k)) for f in flat}) > 1}


def _cell(v, width: int = 15) -> str:
    """One value in a column of ``width`` characters (a space first)."""
    if v is None:
        return f"{'-':>{width}}"
    if isinstance(v, float):
        return f"{v:>{width}.6g}" if math.isfinite(v) else f"{'nan':>{width}}"
    if isinstance(v, list):  # a free parameter's [lower, upper, start]: "lo..hi" (and "@start")
        text = ", ".join("-" if x is None else format(x, ".4g") if isinstance(x, float) else str(x) for x in v)
        if len(v) == 3 and all(x is None or isinstance(x, (int, float)) for x in v):
            lo, hi, ini = v
            text = f"{lo:g}..{'inf' if hi is None else format(hi, 'g')}" + ("" if ini is None else f"@{ini:g}")
        v = text
    text, room = str(v), width - 1  # (a space between columns, also where a value is cut)
    return " " + f"{text if len(text) <= room else text[: room - 1] + '~':>{room}}"


def format_comparison(c: dict) -> str:
    """The comparison as a table, one column per result."""
    n = len(c["results"])
    head = f"{'':<24}" + "".join(f"{'[' + str(i + 1) + ']':>15}" for i in range(n))
    lines = [f"[{i + 1}] {r['file']}: {r['problem']} ({r['model']}), {r['status']}"
             for i, r in enumerate(c["results"])]
    if c["models_differ"]:
        lines.append("models differ: compared on the parameters, terms and modes they share ('-' where one has none)")
    lines += ["", head, "objective"]
    lines.append(f"  {'value':<22}" + "".join(_cell(r["objective"]) for r in c["results"]))
    lines.append(f"  {'(label, unit)':<22}" + "".join(_cell(f"{r['objective_label']} {r['objective_unit']}")
                                                      for r in c["results"]))
    lines.append("parameters")
    for k, vals in c["parameters"].items():
        lines.append(f"  {(k + ' [' + c['units'].get(k, '') + ']') if c['units'].get(k) else k:<22}"
                     + "".join(_cell(v) for v in vals))
    if c["terms"]:
        lines.append("objective terms")
        for k, vals in c["terms"].items():
            lines.append(f"  {k[:22]:<22}" + "".join(_cell(v) for v in vals))
    if c["modes"]:
        lines.append("modes: f [Hz] / damping ratio at the low-speed slopes")
        for lab, vals in c["modes"].items():
            lines.append(f"  {lab[:22]:<22}" + "".join(_cell(None if v is None else
                                                             f"{v[0]:.3g}/{'-' if v[1] is None else format(v[1], '.2f')}")
                                                       for v in vals))
    diff = c["spec_differences"]
    lines.append("spec differences" + ("" if diff else ": none (the same fit description)"))
    for k, vals in diff.items():
        lines.append(f"  {k[:22]:<22}" + "".join(_cell(v) for v in vals))
    return "\n".join(lines)


def plot_comparison(results, names, path) -> None:
    """Every result's damper curves in one figure (force against extension velocity, -0.5 to
    0.5 m/s; a colour per result, a line style per damper)."""
    from damper_casadi.dyno import _curve
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    v = np.linspace(-0.5, 0.5, 401)
    styles = ("-", "--", ":", "-.")
    drawn = 0
    for i, (name, r) in enumerate(zip(names, results)):
        vals = {**r.fixed, **r.params}
        for j, (dname, law) in enumerate(r.dampers.items()):
            try:
                curve = _curve(dname, law, vals, f"result file '{name}'")
                f = curve.force(v)
            except DamperCasadiError:
                continue
            ax.plot(v, f, color=f"C{i}", ls=styles[j % len(styles)], lw=1.2, label=f"[{i + 1}] {dname}")
            drawn += 1
    if not drawn:
        plt.close(fig)
        raise DamperCasadiError("compare --plot: none of the results has a damper curve to draw")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    ax.set_xlabel("extension velocity [m/s] (rebound +)")
    ax.set_ylabel("damper force [N]")
    ax.set_title("damper curves at the optima")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, path)
    plt.close(fig)
