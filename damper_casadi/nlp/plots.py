"""Plots of a fit: the thesis's Figures 5.13-5.15 and the force-velocity curve."""

from __future__ import annotations

import numpy as np

from damper_casadi.plotting import _plt, save_figure


def damper_force(values: dict, axle: str, v: np.ndarray) -> np.ndarray:
    """Force [N] of a corner's damper law at extension velocity ``v`` [m/s]."""
    suf = {"front": "f", "rear": "r", "": ""}[axle]
    if f"c1{suf}" in values and f"vt{suf}" in values:
        c1, c2, vt = values[f"c1{suf}"], values[f"c2{suf}"], values[f"vt{suf}"]
        return c2 * v + (c1 - c2) * vt * np.tanh(v / vt)
    return values[f"c{suf}"] * v


def plot_fit(result, path=None, compare: dict | None = None):
    """Chassis motions, wheel motions, left/right tyre loads and their difference, and the
    damper force-velocity curves (initial and optimal; ``compare`` adds other curves)."""
    plt = _plt()
    tr, tr0 = result.trajectory, result.initial_trajectory
    fig = plt.figure(figsize=(13, 9), constrained_layout=True)
    gs = fig.add_gridspec(3, 2)
    t = tr.t
    # chassis (Figure 5.13)
    a = fig.add_subplot(gs[0, 0])
    for name, scale, unit in (("Z", 1000, "mm"), ("roll", 180 / np.pi, "deg"), ("pitch", 180 / np.pi, "deg")):
        if name in tr.state_names:
            a.plot(t, tr.state(name) * scale, lw=0.7, label=f"{name} [{unit}]")
    a.set_title("chassis motion (optimal)")
    a.set_xlabel("time [s]")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    # wheels (Figure 5.14)
    b = fig.add_subplot(gs[0, 1], sharex=a)
    wheel = [s for s in tr.state_names if s.startswith("z") and not s.endswith("_dot") and s != "Z"]
    for s in wheel:
        b.plot(t, tr.state(s) * 1000, lw=0.6, label=s)
    b.set_title("wheel motion [mm] (optimal)")
    b.set_xlabel("time [s]")
    if wheel:
        b.legend(fontsize=8, ncol=4)
    b.grid(alpha=0.3)
    # tyre loads and transfer (Figure 5.15)
    c = fig.add_subplot(gs[1, :], sharex=a)
    if "F_left" in tr.output_names:
        c.plot(t, tr.output("F_left"), lw=0.6, label="left")
        c.plot(t, tr.output("F_right"), lw=0.6, label="right")
    c.set_ylabel("vertical load [N]")
    c.set_title("left and right tyre loads (optimal)")
    c.legend(fontsize=8)
    c.grid(alpha=0.3)
    d = fig.add_subplot(gs[2, 0], sharex=a)
    d.plot(t, tr0.output("dW"), lw=0.6, color="0.6", label=f"initial, ||dW|| = {result.initial_objective_dW_N:.6g} N")
    d.plot(t, tr.output("dW"), lw=0.6, color="C3", label=f"optimal, ||dW|| = {result.objective_dW_N:.6g} N")
    d.set_xlabel("time [s]")
    d.set_ylabel("F_right - F_left [N]")
    d.set_title("lateral load transfer")
    d.legend(fontsize=8)
    d.grid(alpha=0.3)
    # force-velocity
    e = fig.add_subplot(gs[2, 1])
    vals_opt = dict(result.fixed)
    vals_opt.update(result.params)
    vals_ini = dict(result.fixed)
    vals_ini.update(result.initial_params)
    v = np.linspace(-0.3, 0.3, 301)
    axles = ["front", "rear"] if any(k.endswith("f") for k in vals_opt if k.startswith("c")) else [""]
    drawn = False
    for ax_name in axles:
        try:
            e.plot(v, damper_force(vals_ini, ax_name, v), ls=":", lw=1, label=f"initial {ax_name}".strip())
            e.plot(v, damper_force(vals_opt, ax_name, v), lw=1.2, label=f"optimal {ax_name}".strip())
            drawn = True
        except KeyError:
            pass
    for label, vals in (compare or {}).items():
        for ax_name in axles:
            try:
                e.plot(v, damper_force(vals, ax_name, v), ls="--", lw=0.9, label=f"{label} {ax_name}".strip())
            except KeyError:
                pass
    if drawn:
        e.set_title("damper force-velocity")
        e.set_xlabel("extension velocity [m/s] (rebound +)")
        e.set_ylabel("force [N]")
        e.legend(fontsize=7)
        e.grid(alpha=0.3)
    else:
        e.axis("off")
    fig.suptitle(f"{result.problem}: {result.status}, {result.iterations} iterations, {result.wall_s:.1f} s")
    if path is not None:
        save_figure(fig, path)
    return fig
