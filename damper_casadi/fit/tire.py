"""Objective identification (thesis section 4.5.1, Eq. 4.10, Figure 4.11).

The Pacejka '94 lateral force of the thesis's Appendix A code, with its two Goodyear
coefficient sets (20.0x6.5-13 front, 20.0x8.0-13 rear), gives the car's lateral
acceleration

    n_y = (Fy_fo + Fy_fi + Fy_ro + Fy_ri) / (W g)                     (Eq. 4.10)

as a function of the front and rear slip angles and the front and rear lateral load
transfers. Maximising it over the four shows that equally loaded tyres give the most
grip (1.6168 g at 8.02 deg front, 7.69 deg rear, zero load transfer), which is why
the damper fits minimise load transfer. The thesis ran fminsearch unbounded (it runs
away from some starts); here Ipopt maximises with the load transfers bounded by the
static wheel loads (a tyre cannot carry negative load).

The formula is the code's, kept as written (loads in kN taken negative, the camber
terms as coded); with zero camber it is the standard Pacejka '94 lateral force.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from damper_casadi.errors import DamperCasadiError

#: Goodyear 20.0x6.5-13, 15 psi (front), Appendix A
GOODYEAR_20x6_5_13 = (
    1.5, 44.255739, 1509.8362, -3723.0395, -15.215217, 0.066089451, -0.010564438, 0.29197666,
    -0.037541013, 0.085183467, -0.031927707, -47.678765, -140.27698, 0.88456962, -20.369299,
    -0.0038214868, -0.02874285, 0.2,
)
#: Goodyear 20.0x8.0-13, 15 psi (rear), Appendix A
GOODYEAR_20x8_0_13 = (
    1.5, 44.255739, 1514.9295, -3886.8435, -15.215217, 0.066089451, -0.010564438, 0.29197666,
    -0.037541013, 0.085183467, -0.031927707, -47.678765, -140.27698, 0.88456962, -20.369299,
    -0.0038214868, -0.02874285, 0.2,
)
LBF_TO_KN = 0.00444822162
N_PER_LBF = 4.44822162


def pacejka94_fy(a, load_lbf, alpha_deg, camber_deg=0.0, np_or_ca=np):
    """Lateral force [N] of one tyre (the thesis's code: load in lbf, slip in degrees)."""
    sin, atan, sign = (np.sin, np.arctan, np.sign) if np_or_ca is np else (ca.sin, ca.atan, ca.sign)
    Z = -LBF_TO_KN * load_lbf
    C = a[0]
    D = (a[1] * Z + a[2]) * (1 - a[15] * camber_deg**2) * Z
    BCD = 2 * a[3] * sin(atan(Z / a[4])) * (1 - a[5] * abs(camber_deg))
    B = BCD / (C * D)
    Sh = a[8] * Z + a[9] * a[10] * camber_deg
    Sv = a[11] * Z + a[12] + (a[13] * Z**2 + a[14] * Z) * camber_deg
    ph = alpha_deg + Sh
    E = (a[6] * Z + a[7]) * (a[16] * camber_deg + a[17] * sign(ph))
    return -(D * sin(C * atan(B * ph - E * (B * ph - atan(B * ph)))) + Sv)


@dataclass(frozen=True)
class TireCar:
    """The car of the thesis's tyre study (Appendix A): weight [lbf] and front weight fraction."""

    weight_lbf: float = 680.0
    front_fraction: float = 0.48
    front: tuple = GOODYEAR_20x6_5_13
    rear: tuple = GOODYEAR_20x8_0_13

    @property
    def static_front(self) -> float:
        return self.front_fraction * self.weight_lbf / 2

    @property
    def static_rear(self) -> float:
        return (1 - self.front_fraction) * self.weight_lbf / 2


def lateral_g(car: TireCar, alpha_f, alpha_r, dw_f, dw_r, m=np):
    """Eq. 4.10: the car's lateral acceleration [g]; load transfers in lbf, slips in degrees."""
    fo = pacejka94_fy(car.front, car.static_front + dw_f, alpha_f, np_or_ca=m)
    fi = pacejka94_fy(car.front, car.static_front - dw_f, alpha_f, np_or_ca=m)
    ro = pacejka94_fy(car.rear, car.static_rear + dw_r, alpha_r, np_or_ca=m)
    ri = pacejka94_fy(car.rear, car.static_rear - dw_r, alpha_r, np_or_ca=m)
    return (fo + fi + ro + ri) / (car.weight_lbf * N_PER_LBF)


@dataclass(frozen=True)
class TireOptimum:
    """The maximum lateral acceleration and where it is reached."""

    lateral_g: float
    alpha_f_deg: float
    alpha_r_deg: float
    dW_front_N: float
    dW_rear_N: float
    status: str
    success: bool
    iterations: int

    def to_dict(self) -> dict:
        return {
            "lateral_g": self.lateral_g,
            "alpha_f_deg": self.alpha_f_deg,
            "alpha_r_deg": self.alpha_r_deg,
            "dW_front_N": self.dW_front_N,
            "dW_rear_N": self.dW_rear_N,
            "status": self.status,
            "success": self.success,
            "iterations": self.iterations,
        }


def tire_optimum(car: TireCar | None = None, start=(2.0, 2.0, 109.0, 156.0)) -> TireOptimum:
    """The thesis's objective identification (section 3).

    The thesis's objective identification (section 3): maximise the lateral acceleration of
    Eq. 4.10 over the front and rear slip angles and load transfers, with Ipopt.

    Load transfers are bounded to ``[-W_static, W_static]`` per axle.

    Parameters
    ----------
    car : TireCar, optional
        The car's weights and tyres (default: the thesis's car and Goodyear tyres).
    start : tuple of 4 floats
        Start ``[alpha_f deg, alpha_r deg, dW_f lbf, dW_r lbf]``, the thesis's ``[2; 2; 109; 156]``.

    Returns
    -------
    TireOptimum
        The optimum (Eq. 4.17: 1.596 g) and its slip angles and load transfers.
    """
    car = car or TireCar()
    x = ca.MX.sym("x", 4)
    ny = lateral_g(car, x[0], x[1], x[2], x[3], m=ca)
    # the inner tyres keep a positive load inside the bounds (within 1 lbf)
    lb = [0.5, 0.5, -(car.static_front - 1.0), -(car.static_rear - 1.0)]
    ub = [25.0, 25.0, car.static_front - 1.0, car.static_rear - 1.0]
    x0 = np.clip(np.asarray(start, dtype=float), lb, ub)
    solver = ca.nlpsol("tire_optimum", "ipopt", {"x": x, "f": -ny},
                       {"ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12, "max_iter": 500}, "print_time": False})
    res = solver(x0=x0, lbx=lb, ubx=ub)
    st = solver.stats()
    v = np.array(res["x"]).ravel()
    status = st["return_status"]
    out = TireOptimum(
        lateral_g=float(-res["f"]),
        alpha_f_deg=float(v[0]),
        alpha_r_deg=float(v[1]),
        dW_front_N=float(v[2] * N_PER_LBF),
        dW_rear_N=float(v[3] * N_PER_LBF),
        status=status,
        success=status == "Solve_Succeeded",
        iterations=int(st["iter_count"]),
    )
    if not out.success:
        raise DamperCasadiError(f"tyre objective: Ipopt stopped with {status} at {out.to_dict()}")
    return out


def plot_tire_objective(opt: TireOptimum, path=None, car: TireCar | None = None):
    """Lateral g against front and rear load transfer (slips at the optimum)."""
    from damper_casadi.plotting import _plt, save_figure

    car = car or TireCar()
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    dwf = np.linspace(0, car.static_front - 1, 200)
    dwr = np.linspace(0, car.static_rear - 1, 200)
    axes[0].plot(dwf * N_PER_LBF, lateral_g(car, opt.alpha_f_deg, opt.alpha_r_deg, dwf, 0.0), label="front transfer only")
    axes[0].plot(dwr * N_PER_LBF, lateral_g(car, opt.alpha_f_deg, opt.alpha_r_deg, 0.0, dwr), label="rear transfer only")
    both = np.linspace(0, 0.99, 200)  # up to (not onto) the inner tyres lifting
    axes[0].plot(both * (car.static_front + car.static_rear) * N_PER_LBF,
                 lateral_g(car, opt.alpha_f_deg, opt.alpha_r_deg, both * car.static_front, both * car.static_rear),
                 label="both, in proportion")
    axes[0].set_xlabel("lateral load transfer [N]")
    axes[0].set_ylabel("lateral acceleration [g]")
    axes[0].set_title(f"max {opt.lateral_g:.4f} g at zero transfer (Eq. 4.10)")
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    a = np.linspace(0.5, 20, 200)
    axes[1].plot(a, lateral_g(car, a, opt.alpha_r_deg, 0.0, 0.0), label="front slip (rear at optimum)")
    axes[1].plot(a, lateral_g(car, opt.alpha_f_deg, a, 0.0, 0.0), label="rear slip (front at optimum)")
    axes[1].axvline(opt.alpha_f_deg, color="C0", ls=":")
    axes[1].axvline(opt.alpha_r_deg, color="C1", ls=":")
    axes[1].set_xlabel("slip angle [deg]")
    axes[1].set_ylabel("lateral acceleration [g]")
    axes[1].set_title(f"alpha_f {opt.alpha_f_deg:.2f} deg, alpha_r {opt.alpha_r_deg:.2f} deg")
    axes[1].legend(fontsize=8)
    axes[1].grid(alpha=0.3)
    if path is not None:
        save_figure(fig, path)
    return fig
