"""The figure of a dyno fit: every setting's points against its fitted curve."""

from __future__ import annotations

import math

import numpy as np

from damper_casadi.dyno.table import IN, LBF
from damper_casadi.texttable import setting_text


def plot_fits(data, fits, path, units: str = "us") -> None:
    """Points and fitted curves of every setting, one panel per value of the first setting
    (the others' values as colours), in the shop's convention (bump positive).

    Parameters
    ----------
    data : DynoData
    fits : list of LawFit
        One per setting, in ``data.settings`` order.
    path : str or Path
    units : {"us", "si"}
        in/s and lbf, or m/s and N.
    """
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    vs, fs, vu, fu = (1 / IN, 1 / LBF, "in/s", "lbf") if units == "us" else (1.0, 1.0, "m/s", "N")
    first = data.axes[0] if data.axes else (None,)
    n = len(first)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.2 * rows), constrained_layout=True, squeeze=False)
    for ax in axs.ravel()[n:]:
        ax.set_visible(False)
    vmax = max(float(np.max(np.abs(s.velocity))) for s in data.settings) * 1.05
    v = np.linspace(-vmax, vmax, 301)
    for s, f in zip(data.settings, fits):
        k = first.index(s.setting[0]) if data.axes else 0
        ax = axs.ravel()[k]
        j = len(ax.lines) // 2
        label = ", ".join(f"{nm}={setting_text(x)}" for nm, x in zip(data.setting_names[1:], s.setting[1:])) or "fit"
        ax.plot(-s.velocity * vs, -s.force * fs, "o", ms=3, color=f"C{j % 10}")
        ax.plot(-v * vs, -f.force(v) * fs, "-", lw=1, color=f"C{j % 10}", label=f"{label} (rms {f.rms_N:.3g} N)")
    for k, ax in enumerate(axs.ravel()[:n]):
        title = f"{data.setting_names[0]} = {setting_text(first[k])}" if data.axes else "the damper"
        ax.set(xlabel=f"velocity [{vu}] (bump +)", ylabel=f"force [{fu}] (bump +)", title=f"{title}: {fits[0].law} fit")
        ax.axhline(0, color="0.5", lw=0.5)
        ax.axvline(0, color="0.5", lw=0.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    save_figure(fig, path)
    plt.close(fig)

