"""Which functions of a model (and of a fit problem) are exported as C, with their ports.

Every function is a CasADi function with dense inputs and outputs; its :class:`Port`
descriptions (names, shapes, units, element names) become the export's ``manifest.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from damper_casadi.emit.convert import to_casadi
from damper_casadi.emit.dynamics import SX_OPTIONS
from damper_casadi.symbolic.elements import Damper, symbol


@dataclass(frozen=True)
class Port:
    """One input or output of an exported function.

    ``rows x cols`` column-major doubles; ``elements`` names the rows (states, inputs,
    parameters, outputs) and ``units`` their units, one per row.
    """

    name: str
    rows: int
    cols: int
    description: str
    elements: tuple = ()
    units: tuple = ()

    def to_dict(self) -> dict:
        d = {"name": self.name, "shape": [self.rows, self.cols], "description": self.description}
        if self.elements:
            d["elements"] = list(self.elements)
        if self.units:
            d["units"] = list(self.units)
        return d


@dataclass(frozen=True)
class Exported:
    """A function to export and what its ports mean."""

    function: ca.Function
    description: str
    inputs: tuple
    outputs: tuple
    extra: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.function.name()

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "description": self.description,
            "inputs": [p.to_dict() for p in self.inputs],
            "outputs": [p.to_dict() for p in self.outputs],
        }
        d.update(self.extra)
        return d


def parameter_order(model) -> tuple[str, ...]:
    """The order of the exported parameter vector ``p``: the model's ``PARAMETERS`` (as its
    file lists them), then any others the equations use; the equations' own order is
    alphabetical, which no user reads a table in."""
    used = set(model.dynamics.param_names)
    declared = [n for n in getattr(model.source, "parameters", {}) if n in used]
    return tuple(declared + [n for n in model.dynamics.param_names if n not in declared])


def export_parameter_vector(model, values: dict) -> np.ndarray:
    """``values`` (SI, by name) as the exported ``p``, in :func:`parameter_order`."""
    vals = dict(model.values)
    vals.update(values)
    return np.array([float(vals[n]) for n in parameter_order(model)])


def parameter_units(model) -> tuple[str, ...]:
    """SI unit of each parameter in the exported order ('' when the model does not say)."""
    specs = model.specs
    return tuple(specs[n].si_unit if n in specs and specs[n].kind != "unspecified" else ""
                 for n in parameter_order(model))


def state_units(model) -> tuple[str, ...]:
    u = [c.unit for c in model.topology.coordinates]
    return tuple(u + [f"{x}/s" for x in u])


def input_units(model) -> tuple[str, ...]:
    return tuple(i.unit for i in model.topology.inputs)


def dampers(model) -> list[Damper]:
    return [e for e in model.topology.elements if isinstance(e, Damper)]


def _ports(model, fixed: bool):
    dyn = model.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    X = Port("x", nx, 1, "state [q; qd]", dyn.state_names, state_units(model))
    U = Port("u", nu, 1, "inputs, held over the step", dyn.input_names, input_units(model))
    P = Port("p", npar, 1, "model parameters (the model's PARAMETERS order)", parameter_order(model),
             parameter_units(model))
    return X, U, (None if fixed else P)


def model_functions(model, steps: int, fixed_values: dict | None = None, integrator: str = "rk4",
                    newton: int = 3, prefix: str = "") -> list[Exported]:
    """The model's ODE right-hand side, RK4 step (and the implicit step when ``integrator``
    is one), outputs, damper force law and a whole-lap simulation of ``steps`` steps.

    With ``fixed_values`` (a full parameter set in SI, e.g. the model's with a fitted
    damper) the parameters are constants in the code and no function takes ``p``; otherwise
    ``p`` is in :func:`parameter_order`. Every function's C name starts with ``prefix`` (the
    export uses ``damper_<model>_``, so two exported cars link into one program).
    """
    dyn = model.dynamics
    nx, nu, npar, ny = dyn.nx, len(dyn.input_names), len(dyn.param_names), len(dyn.output_names)
    fixed = fixed_values is not None
    Xp, Up, Pp = _ports(model, fixed)
    x, u, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("h")
    p_sym = ca.SX.sym("p", npar)  # in parameter_order; the equations take dyn.param_names' order
    order = parameter_order(model)
    p_eq = ca.vertcat(*[p_sym[order.index(n)] for n in dyn.param_names])
    p = ca.DM(dyn.parameter_vector(fixed_values)) if fixed else p_eq
    pin = [] if fixed else [p_sym]
    pnames = [] if fixed else ["p"]
    pports = () if fixed else (Pp,)
    H = Port("h", 1, 1, "step", ("h",), ("s",))
    Y = Port("y", ny, 1, "outputs (spring deflections/forces, damper velocities/forces, tyre loads, load transfer)",
             dyn.output_names, dyn.output_units)
    XD = Port("xdot", nx, 1, "state derivative", dyn.state_names, tuple(f"({s})/s" for s in state_units(model)))

    def fn(name, ins, in_names, outs, out_names):
        return ca.Function(prefix + name, ins, [ca.densify(o) for o in outs], in_names, out_names, SX_OPTIONS)

    out = []
    rhs = fn("rhs", [x, u, *pin], ["x", "u", *pnames], [dyn.rhs(x, u, p)], ["xdot"])
    out.append(Exported(rhs, "ODE right-hand side xdot = f(x, u, p)", (Xp, Up, *pports), (XD,)))
    step = fn("rk4_step", [x, u, *pin, h], ["x", "u", *pnames, "h"], [dyn.rk4_step(x, u, p, h)], ["x_next"])
    out.append(Exported(step, "one classical RK4 step of h seconds, input held constant",
                        (Xp, Up, *pports, H), (Port("x_next", nx, 1, "state after the step", dyn.state_names,
                                                    state_units(model)),)))
    from damper_casadi.emit.integrators import step_function

    advance = step_function(dyn, integrator, newton)
    if integrator != "rk4":
        istep = fn(f"{integrator}_step", [x, u, *pin, h], ["x", "u", *pnames, "h"], [advance(x, u, p, h)],
                   ["x_next"])
        out.append(Exported(istep, f"one step of the implicit {integrator} method (L-stable, {newton} simplified "
                                   f"Newton iterations), input held constant",
                            (Xp, Up, *pports, H), (Port("x_next", nx, 1, "state after the step", dyn.state_names,
                                                        state_units(model)),), {"newton_iterations": newton}))
    outputs = fn("outputs", [x, u, *pin], ["x", "u", *pnames], [dyn.outputs(x, u, p)], ["y"])
    out.append(Exported(outputs, "outputs at a state and input", (Xp, Up, *pports), (Y,)))

    ds = dampers(model)
    if ds:
        v = ca.SX.sym("v", len(ds))
        mapping = {s: p[i] for i, s in enumerate(model.eom.p)}
        forces = []
        vsym = symbol("damper_velocity")
        for i, d in enumerate(ds):
            forces.append(to_casadi(d.law.force(vsym), {**mapping, vsym: v[i]}))
        names = tuple(d.name for d in ds)
        dfn = fn("damper_force", [v, *pin], ["v", *pnames], [ca.vertcat(*forces)], ["f"])
        out.append(Exported(dfn, "damper force law of each damper at its extension velocity (positive in rebound)",
                            (Port("v", len(ds), 1, "damper extension velocities", names, ("m/s",) * len(ds)),
                             *pports),
                            (Port("f", len(ds), 1, "damper forces", names, ("N",) * len(ds)),),
                            {"laws": {d.name: type(d.law).__name__ for d in ds}}))

    # whole lap: the step and the outputs at each step's start, accumulated over N steps
    so = ca.Function("step_outputs", [x, u, p_sym, h], [advance(x, u, p_eq, h), dyn.outputs(x, u, p_eq)],
                     SX_OPTIONS)
    acc = so.mapaccum("lap", steps)
    x0 = ca.MX.sym("x0", nx)
    Um = ca.MX.sym("U", nu, steps)
    pm = ca.MX.sym("p", npar)
    hm = ca.MX.sym("h")
    p_fixed = ca.DM(export_parameter_vector(model, fixed_values)) if fixed else None
    Xs, Ys = acc(x0, Um, ca.MX(p_fixed) if fixed else pm, hm)
    sim = ca.Function(prefix + "simulate", [x0, Um, *([] if fixed else [pm]), hm], [Xs, Ys],
                      ["x0", "U", *pnames, "h"], ["X", "Y"])
    out.append(Exported(
        sim, f"whole-lap {integrator} simulation of {steps} steps: X[:, k] is the state after step k, Y[:, k] "
             "the outputs at the start of step k",
        (Port("x0", nx, 1, "initial state (static equilibrium in the example)", dyn.state_names, state_units(model)),
         Port("U", nu, steps, "inputs of each step (one column per step)", dyn.input_names, input_units(model)),
         *pports, H),
        (Port("X", nx, steps, "states after each step", dyn.state_names, state_units(model)),
         Port("Y", ny, steps, "outputs at the start of each step", dyn.output_names, dyn.output_units)),
        {"steps": steps, "integrator": integrator}))
    return out


def problem_functions(problem, prefix: str = "") -> list[Exported]:
    """The fit's objective over the problem's lap (the thesis's ||dW||, Eq. 4.11, by
    default; any objective's reported value otherwise) and its exact gradient with respect
    to the free parameters, the other parameters fixed at the problem's values. The
    objective terms' per-sample data (demand weights, quasi-static loads) are constants of
    the generated code."""
    from damper_casadi.fit.transcription import objective_sweep

    dyn = problem.model.dynamics
    lap, _ = problem.fit_inputs()
    N = lap.n - 1
    nx, nu = dyn.nx, len(dyn.input_names)
    names = tuple(f.name for f in problem.free)
    theta = ca.MX.sym("theta", len(names))
    U = ca.MX.sym("U", nu, N)
    ulast = ca.MX.sym("u_last", nu)
    x0 = ca.MX.sym("x0", nx)
    fit_dyn = problem.dynamics  # with a frequency weighting's filter states where a term has one
    # the car's start, every filter at rest
    bound, _, values = objective_sweep(problem, theta, fit_dyn.augment(x0), U, ulast)
    nt = len(bound.terms)
    if nt == 1:
        value = values[0]
    else:
        scales = problem.start_scales()[:nt]
        value = bound.nlp_objective(values[:nt], scales, ca)
    thesis = problem.objective_terms.is_thesis()
    out_name = "dW_norm" if thesis else "objective"
    unit_of = dict(zip(dyn.param_names, parameter_units(problem.model)))
    units = tuple(unit_of[n] for n in names)
    ins = (Port("theta", len(names), 1, "free parameters", names, units),
           Port("U", nu, N, "inputs of each step (the problem's lap and road)", dyn.input_names,
                input_units(problem.model)),
           Port("u_last", nu, 1, "inputs at the last sample", dyn.input_names, input_units(problem.model)),
           Port("x0", nx, 1, "initial state (static equilibrium" + ("; the frequency weighting's filter starts at "
                "rest)" if fit_dyn is not dyn else ")"), dyn.state_names, state_units(problem.model)))
    in_names = ["theta", "U", "u_last", "x0"]
    obj = ca.Function(prefix + "objective", [theta, U, ulast, x0], [value], in_names, [out_name])
    grad = ca.Function(prefix + "objective_gradient", [theta, U, ulast, x0], [value, ca.densify(ca.gradient(value, theta))],
                       in_names, [out_name, "gradient"])
    extra = {"problem": problem.name, "steps": N, "dt_s": lap.dt, "objective": bound.label,
             "objective_sense": "min" if bound.sense > 0 else "max",
             "fixed": {k: v for k, v in problem.base_values().items() if k not in names}}
    yu = bound.unit or "1"
    what = "weight-transfer norm sqrt(sum dW_i^2) over the N+1 samples" if thesis else \
        f"{bound.label} over the N+1 samples" + (" (weighted terms relative to their start values)" if nt > 1 else "")
    J = Port(out_name, 1, 1, what, (out_name,), (yu,))
    G = Port("gradient", len(names), 1, f"d({bound.label})/dtheta", names, tuple(f"{yu}/({u})" for u in units))
    return [Exported(obj, f"the fit's objective {bound.label}" + (" (thesis Eq. 4.11)" if thesis else ""), ins,
                     (J,), extra),
            Exported(grad, "the objective and its exact (adjoint) gradient in the free parameters", ins, (J, G),
                     extra)]


def problem_inputs(problem, values: dict | None = None) -> dict:
    """Numerical values of the problem functions' inputs at ``values`` (start values by default)."""
    from damper_casadi.simulate import drive_inputs

    lap, roads = problem.fit_inputs()
    vals = problem.start_values()
    vals.update(values or {})
    Uall = drive_inputs(problem.model, lap, roads, problem.inputs)
    theta = np.array([vals[f.name] for f in problem.free])
    return {"theta": theta, "U": Uall[:-1].T, "u_last": Uall[-1],
            "x0": problem.dynamics.car_state(problem.start_state(vals))}
