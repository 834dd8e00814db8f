"""The outcome of a fit: :class:`FitResult` (parameters, objective terms, Ipopt's status,
trajectories) and :class:`SolveError`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from damper_casadi.errors import DamperCasadiError, InputDataError
from damper_casadi.fit.display import LBF_S_PER_IN, UNIT_SYSTEMS, default_units, display_value  # noqa: F401

if TYPE_CHECKING:
    from damper_casadi.simulate import Trajectory


class SolveError(DamperCasadiError):
    """Ipopt did not converge (raised by ``FitProblem.solve(raise_on_failure=True)``).

    Parameters
    ----------
    message : str
        Ipopt's status and what to try.
    result : FitResult
        The failed solve: its ``status`` and last iterate (``params``).
    """

    def __init__(self, message: str, result: "FitResult"):
        super().__init__(message)
        self.result = result


#: ``FitProblem.report`` of a batch's row: the optimum simulated and its step checked (a failed
#: check fails the fit), the start not simulated and no modes (a row keeps the optimum's values)
REPORT_CHECKED = "checked"
#: the relative distance allowed between a simulation at h and at h/2 (of an objective's output
#: over a window before a solve, of every objective term at the optimum after it)
STEP_HALVING_RTOL = 1e-3
#: after a solve, an optimum whose objective terms move by more than this at h/2 is a failure
#: (``Step_Not_Accurate``: the value is mostly the step's error); between STEP_HALVING_RTOL and
#: this it is a result with a warning (radau2 at 5 ms damps the response to a random road's
#: highest frequencies: a quarter car's RMS body acceleration comes out 2.7 % low)
STEP_HALVING_FAIL_RTOL = 0.05


def stop_times(trajectory) -> dict:
    """Each bump and droop stop's share of the lap spent on it [%] and its largest force [N]
    (a trajectory's ``<stop>.bump_engagement`` / ``.rebound_engagement`` outputs; {} without
    stops): an optimum that rides on its stops unseen is no optimum of the damper."""
    if trajectory is None:
        return {}
    import numpy as np

    out: dict = {}
    for name in trajectory.output_names:
        for side in ("bump", "rebound"):
            if name.endswith(f".{side}_engagement"):
                stop = name.rsplit(".", 1)[0]
                e = np.asarray(trajectory.output(name), dtype=float)
                f = np.abs(np.asarray(trajectory.output(f"{stop}.force"), dtype=float))
                rec = out.setdefault(stop, {})
                rec[f"{side}_pct"] = float(100.0 * np.mean(e > 0))
                rec[f"{side}_max_m"] = float(e.max())
                rec["max_force_N"] = float(f.max())
    return out


@dataclass
class FitResult:
    """Outcome of a fit: parameters in SI, objective, Ipopt's status, trajectories.

    Attributes
    ----------
    problem, model : str
        The problem's and the model's names.
    success : bool
        Ipopt reached ``Solve_Succeeded`` (anything else is a failure, with ``status`` saying
        which, and ``params`` the last iterate).
    status : str
        Ipopt's return status.
    iterations : int
        Ipopt iterations (both solves when an L-BFGS stop was polished).
    wall_s : float
        Wall time of the solve [s].
    params, initial_params : dict
        Free parameters [SI] at the optimum and at the start.
    objective, initial_objective : float
        The objective's value at the optimum and the start, in ``objective_unit``
        (``objective_output`` is its label: ``||dW||`` [N] for the thesis's).
    terms, initial_terms, term_units : dict
        Each objective term's value at the optimum and the start, and its unit.
    trajectory, initial_trajectory : Trajectory
        The lap simulated at the optimum and at the start.
    provenance : dict
        What rebuilds the car: model, parameter set, options, integrator, step, lap, problem.
    spec : dict
        The :class:`~damper_casadi.fit.spec.FitSpec` of the fit (``{}`` for a problem built in
        Python): with ``lap_csv``, the copy of a lap CSV, what rebuilds the fit from this result
        alone (:func:`damper_casadi.fit.rebuild.problem_from_result`).
    environment : dict
        The versions of the package, CasADi, Python and NumPy that solved it.
    bounds : dict
        Free parameter -> (lower, upper) [SI]; :attr:`on_bounds` names those on a bound.
    step_check : dict
        An implicit step at the optimum: the NLP's own step (its stage residual, and how far its
        objective terms are from the converged step's, ``objective_rel_diff``) and ``pass``; a
        failed check makes the fit a failure (status ``Step_Not_Converged``).
    modes : dict
        The optimum's linearised modes (:func:`damper_casadi.analysis.modes.modal_damping`):
        each mode's frequency and damping ratio at the dampers' low- and high-speed slopes, and
        ``locked``, the modes damped past twice critical (a locked suspension); ``damped``, the
        damped car's modes at both slopes (what still oscillates, its strain energy in the
        suspension against the tyres) and their ``flags`` (a body riding on its tyres, a nearly
        undamped mode); ``error`` when the model has no modes to give (a massless coordinate).
    bound_multipliers : dict
        Ipopt's multiplier of each free parameter's bounds at the optimum (the NLP's scaled
        units; positive pushes up, negative down): :attr:`bound_pressure` reads it.
    options, timings, calls : dict
        Solver options, where the time went, how often Ipopt called each NLP function.
    """

    problem: str
    model: str
    success: bool
    status: str
    iterations: int
    wall_s: float
    params: dict
    initial_params: dict
    objective: float
    initial_objective: float
    fixed: dict = field(default_factory=dict)
    trajectory: Trajectory | None = None
    initial_trajectory: Trajectory | None = None
    multiple_shooting_objective: float | None = None
    timings: dict = field(default_factory=dict)
    calls: dict = field(default_factory=dict)  # how often Ipopt called each NLP function
    options: dict = field(default_factory=dict)
    kinds: dict = field(default_factory=dict)  # parameter name -> quantity kind (damping, ...)
    objective_output: str = "||dW||"  # the objective's label
    objective_unit: str = "N"
    objective_sense: int = 1  # +1: lower is better; -1: higher is (one term to maximise)
    terms: dict = field(default_factory=dict)  # each objective term's value at the optimum
    initial_terms: dict = field(default_factory=dict)
    term_units: dict = field(default_factory=dict)
    term_signals: dict = field(default_factory=dict, repr=False)
    dampers: dict = field(default_factory=dict)  # damper_constraints.law_descriptions of the model
    provenance: dict = field(default_factory=dict)  # FitProblem.provenance: what rebuilds the car
    bounds: dict = field(default_factory=dict)  # free parameter -> (lower, upper) [SI]
    step_check: dict = field(default_factory=dict)  # an implicit step's Newton iterations at the optimum
    modes: dict = field(default_factory=dict)  # modal_damping at the optimum
    bound_multipliers: dict = field(default_factory=dict)  # Ipopt's lam_x of each free parameter
    spec: dict = field(default_factory=dict, repr=False)  # the FitSpec's to_dict: what rebuilds the fit
    environment: dict = field(default_factory=dict)  # package, CasADi, Python and NumPy versions
    lap_csv: dict | None = field(default=None, repr=False)  # the lap CSV fitted on (rebuild.embedded_lap)
    stops: dict = field(default_factory=dict)  # bump and droop stops: time on them at the optimum (stop_times)
    confidence: dict = field(default_factory=dict)  # each free parameter's band within 0.1 % / 1 % (fit.confidence)
    ride: dict = field(default_factory=dict)  # ISO 2631-1 at the optimum: a_w (Wk) and VDV of the body's acceleration
    #: own constraints (FitProblem.subject_to) at the optimum: name -> rows, range, active rows, multipliers
    constraints: dict = field(default_factory=dict)

    #: a parameter within this fraction of a bound is reported as on it
    BOUND_RTOL = 1e-3
    #: a bound multiplier past this (the NLP's scaled objective per scaled parameter; an
    #: inactive bound's is Ipopt's barrier remainder, ~1e-9) is the optimum pressing on it
    PUSH_TOL = 1e-6

    def __repr__(self) -> str:
        """One line: status, objective, values (the trajectories stay out of it)."""
        vals = ", ".join(f"{k}={v:.6g}" for k, v in self.params.items())
        return (f"FitResult(problem={self.problem!r}, status={self.status!r}, {self.objective_output}="
                f"{self.objective:.6g} {self.objective_unit}, iterations={self.iterations}, params={{{vals}}})")

    def write_trajectory(self, path, model) -> list:
        """Write the optimum's lap as CSV (and Parquet).

        The optimum's lap as CSV with units in the header (:meth:`Trajectory.to_csv`) and,
        where pyarrow is installed, beside it as Parquet (same name, ``.parquet``); returns
        the paths written.

        Parameters
        ----------
        path : str or Path
            The CSV file.
        model : Model
            The fitted model (its outputs' and inputs' units).
        """
        if self.trajectory is None:
            raise DamperCasadiError(f"result '{self.problem}' holds no trajectory to write (a result read from a "
                                    "file keeps only its numbers: re-simulate it with FitProblem.simulate(result.params))")
        dyn = model.dynamics
        units = dict(output_units=dyn.output_units, input_units=[i.unit for i in model.topology.inputs])
        self.trajectory.to_csv(path, **units)
        written = [Path(path)]
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return written
        self.trajectory.to_parquet(Path(path).with_suffix(".parquet"), **units)
        return written + [Path(path).with_suffix(".parquet")]

    def write_mat(self, path, model) -> None:
        """Write the fit as a MATLAB file.

        The fit as a MATLAB ``.mat`` file: status, objective, parameters and the optimum's
        trajectory (:func:`damper_casadi.fit.matfile.write_result_mat`).

        Parameters
        ----------
        path : str or Path
            The ``.mat`` file.
        model : Model
            The fitted model (its outputs' and inputs' units).
        """
        from damper_casadi.fit.matfile import write_result_mat

        write_result_mat(self, Path(path), model)

    def to_dataframe(self):
        """The optimum's trajectory as a pandas DataFrame (:meth:`Trajectory.to_dataframe`)."""
        return self.trajectory.to_dataframe()

    def _repr_html_(self) -> str:
        """A table in Jupyter: each free parameter with its unit, start, optimum and bounds."""
        import html

        rows = "".join(
            f"<tr><td>{html.escape(k)}</td><td>{self.initial_params.get(k, float('nan')):.6g}</td><td>{v:.6g}</td>"
            f"<td>{html.escape(str(self.bounds.get(k, '')))}</td></tr>" for k, v in self.params.items())
        head = (f"<p><b>{html.escape(self.problem)}</b>: {html.escape(self.status)}, {html.escape(self.objective_output)}"
                f" = {self.objective:.6g} {html.escape(self.objective_unit)} (start {self.initial_objective:.6g}),"
                f" {self.iterations} iterations, {self.wall_s:.1f} s</p>")
        return head + ("<table><tr><th>parameter [SI]</th><th>start</th><th>optimum</th><th>bounds</th></tr>"
                       f"{rows}</table>")

    @property
    def failure_reason(self) -> str:
        """Why the fit is not a result ("" when it is): Ipopt's status, or what the check of the
        optimum's implicit step found."""
        if self.success:
            return ""
        c = self.step_check or {}
        if c.get("message") or c.get("error"):
            return f"{self.status}: {c.get('message') or c.get('error')}"
        return f"Ipopt did not converge ({self.status}) after {self.iterations} iterations"

    @property
    def on_bounds(self) -> dict:
        """Free parameters on, or within 0.1 % of, a bound: name -> "lower" or "upper" (an
        optimum there is the bound's, not the car's: widen it or say why it holds)."""
        out = {}
        for k, v in self.params.items():
            lo, hi = self.bounds.get(k, (None, None))
            for side, b in (("lower", lo), ("upper", hi)):
                if b is None or not math.isfinite(b):
                    continue
                span = (hi - lo) if lo is not None and hi is not None and math.isfinite(hi - lo) else 0.0
                tol = self.BOUND_RTOL * (abs(b) if b != 0 else span)
                if abs(v - b) <= tol:
                    out[k] = side
        return out

    @property
    def bound_pressure(self) -> dict:
        """Of the parameters :attr:`on_bounds`, those the optimum presses against: name ->
        True when Ipopt's bound multiplier says the objective would improve past the bound
        (the optimum is the bound's: widening it moves the optimum), False when the bound is
        merely touched (the optimum lies on it by itself, a flat direction)."""
        out = {}
        for k, side in self.on_bounds.items():
            lam = self.bound_multipliers.get(k)
            if lam is None:
                continue
            out[k] = bool(lam > self.PUSH_TOL) if side == "upper" else bool(lam < -self.PUSH_TOL)
        return out

    def bound_notes(self) -> list[str]:
        """One line per parameter on a bound, saying whether the optimum presses past it."""
        out = []
        push = self.bound_pressure
        for k, side in self.on_bounds.items():
            if push.get(k):
                out.append(f"{k} is on its {side} bound and the optimum presses past it (the bound's optimum, not "
                           f"the car's: widen the bound or say why it holds)")
            else:
                out.append(f"{k} is on its {side} bound" + (" (touching it; the objective does not press past it)"
                                                            if k in push else ""))
        return out

    def mode_notes(self) -> list[str]:
        """The locked modes and the damped car's flags, one line each.

        Locked: a damping ratio past twice critical; flags: a body riding on its tyres, a nearly
        undamped mode."""
        return list((self.modes or {}).get("locked", ())) + list((self.modes or {}).get("flags", ()))

    @property
    def params_display(self) -> dict:
        """Values in the thesis's units: damping in lbf*s/in, knee velocity in in/s, inertance
        in kg, others in SI (by each parameter's kind, see :func:`display_value`)."""
        return {k: display_value(self.kinds.get(k, "unspecified"), v) for k, v in self.params.items()}

    def to_dict(self) -> dict:
        """The result as JSON-ready data.

        The result as JSON-ready data: what ``solve --out`` writes as ``<problem>.json``
        (status, objective, parameters with bounds, terms, provenance, damper laws, ...)."""
        d = {
            "name": self.problem,
            "model": self.model,
            "success": self.success,
            "status": self.status,
            # the objective's value in objective_unit (files of 0.2 and before also wrote it as
            # objective_dW_N: old_result_keys reads them)
            "objective": self.objective,
            "objective_label": self.objective_output,
            "objective_unit": self.objective_unit,
            "initial_objective": self.initial_objective,
            "objective_sense": "min" if self.objective_sense > 0 else "max",
            "terms": {k: {"initial": self.initial_terms.get(k), "optimal": v, "unit": self.term_units.get(k, "")}
                      for k, v in self.terms.items()},
            "params": dict(self.params),
            "kinds": dict(self.kinds),
            "dampers": dict(self.dampers),
            "initial_params": dict(self.initial_params),
            "params_display": {k: {"value": v[0], "unit": v[1]} for k, v in self.params_display.items()},
            "fixed": dict(self.fixed),
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "timings_s": dict(self.timings),
            "function_calls": dict(self.calls),
            "options": dict(self.options),
            "provenance": dict(self.provenance),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "step_check": dict(self.step_check),
            "on_bounds": self.on_bounds,
            "bound_multipliers": dict(self.bound_multipliers),
            "bound_pressure": self.bound_pressure,
            "modes": dict(self.modes),
        }
        if self.stops:
            d["stops"] = dict(self.stops)
        if self.confidence:
            d["confidence"] = dict(self.confidence)
        if self.ride:
            d["ride"] = dict(self.ride)
        if self.constraints:
            d["constraints"] = {k: dict(v) for k, v in self.constraints.items()}
        if self.multiple_shooting_objective is not None:
            d["multiple_shooting_objective"] = self.multiple_shooting_objective
        d["environment"] = dict(self.environment)
        if self.spec:
            d["spec"] = dict(self.spec)
        if self.lap_csv:
            d["lap_csv"] = dict(self.lap_csv)
        return d

    def write_files(self, out, name: str, model, units: str | None = None, plot=None, draw=None) -> dict:
        """Write a stage's files.

        A stage's files, as ``solve --out`` and ``run --out`` both write them into ``out``:
        ``<name>.json`` (:meth:`to_dict`: what ``damper-table``, ``export-c --fitted`` and
        ``solve R.json`` read), ``<name>.png``, ``<name>_dampers.csv`` (the dyno table, where
        one can be drawn), ``<name>_trajectory.csv`` (and ``.parquet``), ``<name>.mat`` and
        the damper-velocity histogram ``<name>_damper_velocity.csv`` and ``.png``.

        Parameters
        ----------
        out : Path
            The folder (made where missing).
        name : str
            The stage's (problem's) name.
        model : Model
            The fitted car (the trajectory's units, the MAT file's names).
        units : {"si", "us"}, optional
            The plot's parameter units.
        plot : callable, optional
            ``plot(path)`` in place of drawing :meth:`plot` here (``run`` draws in the
            background).
        draw : callable, optional
            ``draw(path, fn, *args)`` runs ``fn(*args)``, which draws the figure ``path``, in
            place of calling it here (``run``'s background worker draws the histogram too).

        Returns
        -------
        dict
            ``written``: the paths; ``no_table``: why no dyno table was written, or None."""
        import json
        from pathlib import Path

        from damper_casadi.dyno import write_result_table
        from damper_casadi.inputs.lap import write_atomic

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        written = [out / f"{name}.json"]
        write_atomic(written[0], json.dumps(self.to_dict(), indent=2))
        if plot is not None:
            plot(out / f"{name}.png")
        else:
            from damper_casadi.plotting import _plt

            _plt().close(self.plot(out / f"{name}.png", units=units))
        written.append(out / f"{name}.png")
        no_table = write_result_table(self, out / f"{name}_dampers.csv")
        if not no_table:
            written.append(out / f"{name}_dampers.csv")
        if self.trajectory is not None:
            written += self.write_trajectory(out / f"{name}_trajectory.csv", model)
            written += self.write_velocity_histogram(out, name, model, draw)
        self.write_mat(out / f"{name}.mat", model)
        written.append(out / f"{name}.mat")
        return {"written": written, "no_table": no_table}

    def velocity_histogram(self, model):
        """The damper-velocity histogram of the optimum's lap, split at each law's knee.

        Parameters
        ----------
        model : Model
            The fitted car (its dampers' laws give the knees).

        Returns
        -------
        DamperHistogram
            See :mod:`~damper_casadi.analysis.damper_velocity`."""
        from damper_casadi.analysis.damper_velocity import from_trajectory

        if self.trajectory is None:
            raise InputDataError(f"fit '{self.problem}' keeps no trajectory (a result read from a file): simulate "
                                 f"its optimum first")
        return from_trajectory(model, self.trajectory, {**self.fixed, **self.params}, f"fit {self.problem}")

    def write_velocity_histogram(self, out, name: str, model, draw=None) -> list:
        """Write the damper-velocity histogram's CSV and figure.

        ``<name>_damper_velocity.csv`` and ``.png`` in ``out`` (none for a model without
        dampers); ``draw(path, fn, *args)`` draws the figure elsewhere (see :meth:`write_files`).

        Parameters
        ----------
        out : Path
        name : str
        model : Model
        draw : callable, optional

        Returns
        -------
        list of Path"""
        if not self.dampers:
            return []
        h = self.velocity_histogram(model)
        out = Path(out)
        paths = [h.write_csv(out / f"{name}_damper_velocity.csv"), out / f"{name}_damper_velocity.png"]
        title = f"{name}: damper velocity at the optimum (dashed: the knees)"
        if draw is None:
            h.plot(paths[1], title)
        else:
            draw(paths[1], h.plot, paths[1], title)
        return paths

    @classmethod
    def from_dict(cls, d: dict, where: str = "result file") -> "FitResult":
        """A result from :meth:`to_dict`'s data (a result file), without its trajectories (the
        file keeps only its numbers: re-simulate with ``problem_from_result(d).simulate(params)``).
        Files written by 0.2 and before (``objective_dW_N``) load too.

        Parameters
        ----------
        d : dict
            The data.
        where : str
            What names it in an error.

        Raises
        ------
        DamperCasadiError
            A field a result must have is missing or of the wrong type."""
        d = old_result_keys(d)
        need: dict[str, Any] = {"name": str, "model": str, "success": bool, "status": str, "params": dict,
                                "objective": (int, float)}
        bad = [k for k, t in need.items() if not isinstance(d.get(k) if isinstance(d, dict) else None, t)]
        if bad:
            raise DamperCasadiError(f"{where}: not a fit's result ({', '.join(bad)} missing or of the wrong type); "
                                    "write it with 'damper-casadi solve --out'")
        terms = d.get("terms") or {}
        return cls(
            problem=d["name"], model=d["model"], success=d["success"], status=d["status"],
            iterations=int(d.get("iterations", 0)), wall_s=float(d.get("wall_s", float("nan"))),
            params=dict(d["params"]), initial_params=dict(d.get("initial_params") or {}),
            objective=float(d["objective"]), initial_objective=float(d.get("initial_objective", float("nan"))),
            fixed=dict(d.get("fixed") or {}), multiple_shooting_objective=d.get("multiple_shooting_objective"),
            timings=dict(d.get("timings_s") or {}), calls=dict(d.get("function_calls") or {}),
            options=dict(d.get("options") or {}), kinds=dict(d.get("kinds") or {}),
            objective_output=str(d.get("objective_label", "||dW||")), objective_unit=str(d.get("objective_unit", "N")),
            objective_sense=-1 if d.get("objective_sense") == "max" else 1,
            terms={k: v.get("optimal") for k, v in terms.items()},
            initial_terms={k: v.get("initial") for k, v in terms.items()},
            term_units={k: v.get("unit", "") for k, v in terms.items()},
            dampers=dict(d.get("dampers") or {}), provenance=dict(d.get("provenance") or {}),
            bounds={k: tuple(v) for k, v in (d.get("bounds") or {}).items()},
            step_check=dict(d.get("step_check") or {}), modes=dict(d.get("modes") or {}),
            bound_multipliers=dict(d.get("bound_multipliers") or {}), spec=dict(d.get("spec") or {}),
            environment=dict(d.get("environment") or {}), lap_csv=d.get("lap_csv"), stops=dict(d.get("stops") or {}),
            confidence=dict(d.get("confidence") or {}), ride=dict(d.get("ride") or {}),
            constraints=dict(d.get("constraints") or {}),
        )

    def plot(self, path=None, units: str | None = None):
        """The fit's figure (:func:`~damper_casadi.fit.plots.plot_fit`).

        Parameters
        ----------
        path : str or Path, optional
            Write it there (its suffix names the format).
        units : {"si", "us"}, optional
            The units of the parameters in the titles (default: the problem's).
        """
        from damper_casadi.fit.plots import plot_fit

        return plot_fit(self, path, units=units)


def environment() -> dict:
    """The versions a result records: damper_casadi, CasADi, Python, NumPy and SymPy."""
    import platform

    import casadi
    import numpy
    import sympy

    from damper_casadi._version import __version__

    return {"damper_casadi": __version__, "casadi": str(getattr(casadi, "__version__", "?")), "python": platform.python_version(),
            "numpy": numpy.__version__, "sympy": sympy.__version__, "platform": platform.platform(terse=True)}


#: a row's or result file's keys in 0.2 and before -> today's (the objective was "objective_dW_N"
#: whatever its unit)
OLD_KEYS = {"objective_dW_N": "objective", "initial_objective_dW_N": "initial_objective",
            "multiple_shooting_dW_N": "multiple_shooting_objective"}


def old_result_keys(d: dict) -> dict:
    """``d`` (a result file's data or a journal's row) with the keys of files written before 0.3
    renamed to today's (:data:`OLD_KEYS`); today's keys win where both are there."""
    if not isinstance(d, dict) or not any(k in d for k in OLD_KEYS):
        return d
    out = {OLD_KEYS.get(k, k): v for k, v in d.items() if k in OLD_KEYS}
    out.update({k: v for k, v in d.items() if k not in OLD_KEYS})
    return out
