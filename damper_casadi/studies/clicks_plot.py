"""The figure of a clicks search: the continuous optimum's damper curves against the best settings'."""

from __future__ import annotations

import numpy as np


def plot_clicks(result, path, top: int = 3) -> None:
    """One panel per axle: force against velocity of the optimum's law and of the ``top`` best
    combinations' settings (at the wheel, rebound positive)."""
    from damper_casadi.dyno.lawfit import law_functions
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    keys = list(result.maps)
    fig, axs = plt.subplots(1, len(keys), figsize=(6.2 * len(keys), 4.6), constrained_layout=True, squeeze=False)
    v = np.linspace(-0.4, 0.4, 401)
    opt = (result.optimum or {}).get("params") or {}
    for ax, key in zip(axs[0], keys):
        law = result.maps[key]["law"]
        names, _, f, _ = law_functions(law)
        model_names = [result.maps[key]["parameters"][n] for n in names]
        for i, r in enumerate(result.ranked[:top]):
            vals = [r["params"][m] for m in model_names]
            ax.plot(v, np.asarray(f(v, vals)) * np.ones_like(v), color=f"C{i}",
                    label=f"#{i + 1} " + " ".join(f"{k}={x}" for k, x in r[key].items()))
        if opt and all(m in opt for m in model_names):
            ax.plot(v, np.asarray(f(v, [opt[m] for m in model_names])) * np.ones_like(v), "k--", lw=2,
                    label="continuous optimum")
        ax.set(xlabel="velocity at the wheel [m/s] (rebound +)", ylabel="force [N]",
               title=f"{key}: {law} map {result.maps[key]['path'] or ''}")
        ax.axhline(0, color="0.5", lw=0.5)
        ax.axvline(0, color="0.5", lw=0.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{result.problem}: clicks against the continuous optimum ({result.objective['label']})")
    save_figure(fig, path)
    plt.close(fig)

