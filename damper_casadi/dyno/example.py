"""The bundled dyno example: a synthetic two-way adjustable damper, 5 bump x 5 rebound clicks.

**Synthetic**, not measured: every setting's curve is the asymmetric knee law
(:class:`~damper_casadi.symbolic.elements.AsymmetricKneeLaw`) with the parameters of
:func:`true_parameters`, sampled at a shop's usual peak velocities (0.5 to 15 in/s each way)
and given Gaussian noise of :data:`NOISE_LBF`, written as a shock dyno's peak table would be
(in/s and lbf, bump positive). Click 0 is the softest. Its known parameters are what the tests
fit back.

``python -m damper_casadi.dyno.example OUT.csv`` (or ``damper-casadi dyno example OUT.csv``)
writes it again; the bundled file is ``damper_casadi/data/dyno/example_2way_5x5.csv``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from damper_casadi.dyno.table import IN, LBF

CLICKS = tuple(range(5))
#: the dyno's peak velocities [in/s], each way
VELOCITIES_IN_S = (0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 15.0)
NOISE_LBF = 1.5
SEED = 2009
BUNDLED = Path(__file__).resolve().parents[1] / "data" / "dyno" / "example_2way_5x5.csv"


def true_parameters(bump: float, rebound: float) -> dict:
    """The example damper's asymmetric-knee parameters [SI] at ``bump`` and ``rebound``
    clicks (0 softest): each click stiffens its own direction's low-speed slope by 45 %, its
    high-speed slope by a step, and moves its knee down."""
    return {"c1_bump": 900.0 * 1.45 ** bump, "c2_bump": 500.0 + 120.0 * bump, "vt_bump": 0.06 - 0.004 * bump,
            "c1_reb": 1200.0 * 1.45 ** rebound, "c2_reb": 650.0 + 160.0 * rebound, "vt_reb": 0.07 - 0.005 * rebound}


def true_force(bump: float, rebound: float, v) -> np.ndarray:
    """The example's noiseless force [N] at extension velocities ``v`` [m/s] (model convention)."""
    from damper_casadi.dyno.lawfit import law_functions

    names, _, f, _ = law_functions("asymmetric_knee")
    p = true_parameters(bump, rebound)
    v = np.asarray(v, dtype=float)
    return np.asarray(f(v, [p[n] for n in names]), dtype=float) * np.ones_like(v)


def example_csv(seed: int = SEED, noise_lbf: float = NOISE_LBF) -> str:
    """The example's peak table as CSV text (bump positive, in/s and lbf)."""
    rng = np.random.default_rng(seed)
    lines = ["# synthetic dyno data of a two-way adjustable damper (damper_casadi.dyno.example): the asymmetric knee",
             f"# law at every click, Gaussian noise {noise_lbf:g} lbf; signs: bump (compression) positive",
             "bump_click,rebound_click,velocity [in/s],force [lbf]"]
    vin = np.array(VELOCITIES_IN_S)
    for b in CLICKS:
        for r in CLICKS:
            v_dyno = np.concatenate([vin, -vin])  # bump first, then rebound
            f_model = true_force(b, r, -v_dyno * IN)
            f_dyno = -f_model / LBF + rng.normal(0.0, noise_lbf, v_dyno.size)
            lines += [f"{b},{r},{v:g},{f:.2f}" for v, f in zip(v_dyno, f_dyno)]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m damper_casadi.dyno.example OUT.csv", file=sys.stderr)
        return 2
    Path(argv[0]).write_text(example_csv(), encoding="utf-8")
    print(f"wrote {argv[0]}: {len(CLICKS)} x {len(CLICKS)} settings, {2 * len(VELOCITIES_IN_S)} points each")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
