"""Plots (the only module that imports matplotlib, and only when a plot is asked for)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.lap import G0


def _plt():
    import matplotlib

    if not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Save through a temporary file in the target folder, so no half-written image is left;
    the file's suffix names its format (``.png``, ``.pdf``, ``.svg``, ...)."""
    from damper_casadi.textfile import atomic_output

    formats = fig.canvas.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise DamperCasadiError(f"plot output '{path}': {'.' + suffix if suffix else 'no suffix'} is not an image "
                                f"format; allowed: {', '.join('.' + f for f in sorted(formats))}")

    with atomic_output(path, "plot output", DamperCasadiError) as tmp:
        fig.savefig(tmp, dpi=dpi)
    return Path(path)


def plot_lap(lap, path: str | Path | None = None, car=None):
    """Channels against time, the g-g diagram and (when the lap has positions) the track
    map coloured by speed. Returns the figure; saves it when ``path`` is given."""
    plt = _plt()
    has_map = lap.x is not None and lap.y is not None
    fig = plt.figure(figsize=(13, 7.5), constrained_layout=True)
    gs = fig.add_gridspec(3, 3)
    t = np.asarray(lap.t)
    ax1 = fig.add_subplot(gs[0, 0:2])
    ax1.plot(t, lap.ay / G0, lw=0.8, label="a_y (left +)")
    ax1.plot(t, lap.ax / G0, lw=0.8, label="a_x (forward +)")
    if np.any(lap.az != 0):
        ax1.plot(t, lap.az / G0, lw=0.8, label="a_z (up +)")
    ax1.set_ylabel("acceleration [g]")
    ax1.legend(loc="upper right", ncol=3, fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"{lap.name}: {lap.duration:.1f} s, {lap.n} samples at {lap.dt * 1000:.3g} ms")
    ax2 = fig.add_subplot(gs[1, 0:2], sharex=ax1)
    ax2.plot(t, lap.speed * 3.6, lw=0.8, color="k")
    ax2.set_ylabel("speed [km/h]")
    ax2.grid(alpha=0.3)
    ax3 = fig.add_subplot(gs[2, 0:2], sharex=ax1)
    s = lap.summary()
    if lap.curvature is not None:
        ax3.plot(t, lap.curvature, lw=0.8, color="tab:purple")
        ax3.set_ylabel("path curvature [1/m]")
    else:
        ax3.plot(t, lap.travelled, lw=0.8, color="tab:purple")
        ax3.set_ylabel("distance [m]")
    ax3.set_xlabel("time [s]")
    ax3.grid(alpha=0.3)
    col = 2
    gg = fig.add_subplot(gs[0:2, col] if has_map else gs[:, col])
    if car is not None:  # the ellipse bounds the tyre force: add drag back to a_x
        gg.scatter(lap.ay / G0, (lap.ax + car.drag_per_mass * lap.speed**2) / G0, s=2, c=lap.speed * 3.6,
                   cmap="viridis")
        ylab = "a_x + drag/m [g] (tyre force)"
    else:
        gg.scatter(lap.ay / G0, lap.ax / G0, s=2, c=lap.speed * 3.6, cmap="viridis")
        ylab = "a_x [g]"
    if car is not None:
        th = np.linspace(0, 2 * np.pi, 400)
        axl = np.where(np.sin(th) >= 0, car.ax_traction_g, car.ax_brake_g)
        gg.plot(car.ay_max_g * np.cos(th), axl * np.sin(th), "r--", lw=0.8, label="friction ellipse")
        gg.legend(fontsize=8)
    gg.set_xlabel("a_y [g]")
    gg.set_ylabel(ylab)
    gg.set_title(f"g-g: max |a_y| {s['max_ay_g']:.2f} g, a_x {s['min_ax_g']:.2f}..{s['max_ax_g']:.2f} g")
    gg.set_aspect("equal", adjustable="datalim")
    gg.grid(alpha=0.3)
    if has_map:
        mp = fig.add_subplot(gs[2, col])
        sc = mp.scatter(lap.x, lap.y, s=2, c=lap.speed * 3.6, cmap="viridis")
        mp.set_aspect("equal", adjustable="datalim")
        mp.set_title("track, coloured by speed")
        mp.set_xlabel("x [m]")
        mp.set_ylabel("y [m]")
        fig.colorbar(sc, ax=mp, label="speed [km/h]")
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_roads(roads, path: str | Path | None = None, profile=None):
    """Wheel road heights against time and, for an ISO profile, its PSD against the class."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2 if profile is not None else 1, figsize=(12, 3.8), constrained_layout=True, squeeze=False)
    a = axes[0, 0]
    for c in ("lf", "rf", "lr", "rr"):
        a.plot(roads.t, roads[c] * 1000, lw=0.6, label=c)
    a.set_xlabel("time [s]")
    a.set_ylabel("road height [mm]")
    a.set_title(roads.description)
    a.legend(fontsize=8, ncol=4)
    a.grid(alpha=0.3)
    if profile is not None:
        from damper_casadi.inputs.roads import N0, psd_estimate

        b = axes[0, 1]
        f, p = psd_estimate(profile.z_left, profile.dx)
        k = f > 0
        b.loglog(f[k], p[k], lw=0.8, label="left track (Welch)")
        if profile.gd_n0:
            b.loglog(f[k], profile.gd_n0 * (f[k] / N0) ** -profile.waviness, "k--", lw=0.8,
                     label=f"Gd(n0) (n/n0)^-{profile.waviness:g}")
        b.set_xlabel("spatial frequency n [cycles/m]")
        b.set_ylabel("Gd(n) [m^3]")
        b.legend(fontsize=8)
        b.grid(alpha=0.3, which="both")
    if path is not None:
        save_figure(fig, path)
    return fig
