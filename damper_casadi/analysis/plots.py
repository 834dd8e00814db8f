"""Plots of the linear analyses: root locus in the thesis's style, Bode magnitudes."""

from __future__ import annotations

import numpy as np

from damper_casadi.plotting import _plt, save_figure


def _sgrid(ax, wmax: float) -> None:
    """Damping-ratio rays and natural-frequency arcs (Matlab's sgrid)."""
    for z in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9):
        th = np.arccos(z)
        r = wmax * 1.05
        ax.plot([0, -r * np.cos(th)], [0, r * np.sin(th)], ":", color="0.75", lw=0.7, zorder=0)
        ax.plot([0, -r * np.cos(th)], [0, -r * np.sin(th)], ":", color="0.75", lw=0.7, zorder=0)
        ax.annotate(f"{z:g}", (-r * np.cos(th), r * np.sin(th)), fontsize=7, color="0.5")
    ticks = np.linspace(0, wmax, 6)[1:]
    for w in ticks:
        t = np.linspace(np.pi / 2, 3 * np.pi / 2, 100)
        ax.plot(w * np.cos(t), w * np.sin(t), ":", color="0.8", lw=0.7, zorder=0)
        ax.annotate(f"{w:.3g}", (-w, 0), fontsize=7, color="0.5", ha="right", va="bottom")


def plot_root_locus(rl, path=None, ax=None):
    """The s-plane: each branch, first poles green, last red, branches labelled with the
    mode they start from, damping-ratio and natural-frequency grid lines."""
    plt = _plt()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(9, 7), constrained_layout=True)
    P = rl.poles
    wmax = float(np.max(np.abs(P)))
    _sgrid(ax, wmax)
    labels = sorted(set(rl.labels), key=lambda lab: min(abs(P[0, j]) for j in range(P.shape[1])
                                                      if rl.labels[j] == lab))
    colors = {lab: plt.cm.tab10(i % 10) for i, lab in enumerate(labels)}
    seen = set()
    for j in range(P.shape[1]):
        lab = rl.labels[j]
        ax.plot(P[:, j].real, P[:, j].imag, "-", color=colors[lab], lw=1.4,
                label=lab if lab not in seen else None)
        seen.add(lab)
    ax.plot(P[0].real, P[0].imag, "o", color="green", ms=6, label=f"{rl.gain} = {rl.gains[0]:.4g} {rl.gain_unit}")
    ax.plot(P[-1].real, P[-1].imag, "o", color="red", ms=6, label=f"{rl.gain} = {rl.gains[-1]:.4g} {rl.gain_unit}")
    upper = sorted((j for j in range(P.shape[1]) if P[0, j].imag > 0), key=lambda j: P[0, j].imag)
    last_y, shift = None, 0
    for j in upper:
        y = P[0, j].imag
        shift = shift + 9 if last_y is not None and abs(y - last_y) < 0.03 * wmax else 0
        last_y = y
        ax.annotate(rl.labels[j], (P[0, j].real, y), xytext=(6, shift), textcoords="offset points",
                    fontsize=8, va="center")
    ax.axhline(0, color="0.5", lw=0.6)
    ax.axvline(0, color="0.5", lw=0.6)
    unit = " (raw thesis units)" if rl.raw_units else ""
    ax.set(xlabel=f"real axis [1/s]{unit}", ylabel=f"imaginary axis [rad/s]{unit}",
           title=f"root locus of {rl.model}: {rl.gain} ({', '.join(rl.parameters)}) "
                 f"{rl.gains[0]:.4g} -> {rl.gains[-1]:.4g} {rl.gain_unit}")
    ax.legend(fontsize=8, loc="upper left")
    if fig is not None and path is not None:
        save_figure(fig, path)
    return fig if fig is not None else ax.figure


def plot_bode(fr, path=None):
    """Magnitude of each output's response to each road input against frequency."""
    plt = _plt()
    outs = fr.output_names
    fig, axes = plt.subplots(len(outs), 1, figsize=(9, 2.6 * len(outs)), sharex=True, constrained_layout=True,
                             squeeze=False)
    for i, (ax, name) in enumerate(zip(axes[:, 0], outs)):
        for j, inp in enumerate(fr.input_names):
            ax.loglog(fr.freq_hz, np.abs(fr.H[:, i, j]), label=f"from {inp}")
        ax.set_ylabel(f"|{name}| / road\n[{fr.output_units[i]}/m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("frequency [Hz]")
    fig.suptitle(f"{fr.model}: frequency response to road displacement")
    if path is not None:
        save_figure(fig, path)
    return fig
