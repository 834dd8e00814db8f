"""Problem files: a fit described in TOML, found by name (bundled) or path.

::

    [problem]
    name = "full7_knee4"
    description = "..."
    model = "full_car_7dof"
    params = "unm_fsae_2007"            # a bundled set or a path
    options = { damper = "knee", tyre_liftoff = true, inerters = false }

    [lap]
    source = "default"                  # default | quick | slalom | a lap CSV path
    dt = "0.005 s"

    [road]
    kind = "iso8608"                    # iso8608 | uniform | none
    class = "B"
    seed = 1

    [free]                              # bounds and optional start values, with units
    c1f = { lower = "0 N*s/m", upper = "50000 N*s/m" }
    c2f = { lower = "0 N*s/m", upper = "50000 N*s/m", initial = "1000 N*s/m" }

    [fixed]                             # parameter values replacing the set's
    vtf = "0.05 m/s"

    [constraints]
    c2_le_c1 = false
    wheel_travel = "1 in"               # optional

    [solver]
    steps_per_interval = 50
    hessian = "limited-memory"
    max_iter = 200
    transcription = "single_shooting"   # or "multiple_shooting" (the default when absent)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from damper_casadi.errors import ParameterError, UnknownNameError
from damper_casadi.params import ParamSpec

LAP_SOURCES = ("default", "quick", "slalom")
ROAD_KINDS = ("iso8608", "uniform", "none")
QUICK_DURATION = 1.0
QUICK_DT = 0.005


def problems_dir() -> Path:
    return Path(str(resources.files("damper_casadi.problems")))


def problem_names() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in problems_dir().glob("*.toml")))


def problem_path(ref: str | Path) -> Path:
    """Path of a bundled problem (by name) or of a user's file (by path)."""
    from damper_casadi.catalog import bundled_or_file

    return bundled_or_file(ref, problems_dir(), problem_names(), "problem file", "problem", "bundled problems")


@dataclass(frozen=True)
class ProblemSpec:
    """A parsed, checked problem file (no model built yet)."""

    path: Path
    name: str
    description: str
    model: str
    params: str
    options: dict
    lap_source: str
    dt: float
    road: dict
    free: dict  # name -> (lower, upper, initial or None) in SI
    fixed: dict
    c2_le_c1: bool
    wheel_travel: float | None
    steps_per_interval: int
    hessian: str
    max_iter: int
    transcription: str = "multiple_shooting"


def _si(path: Path, table: str, key: str, raw, spec: ParamSpec) -> float:
    """One value with its unit, checked and in SI (errors name the file, table and key)."""
    from damper_casadi.params import parse_value

    return parse_value(path, table, key, raw, spec, "si")[0]


def _spec(key: str, kind: str, description: str, bound: str = "any") -> ParamSpec:
    return ParamSpec(key, kind, description, bound)


def load_problem_spec(ref: str | Path) -> ProblemSpec:
    """Read and check a problem file; errors name the file, table and key."""
    from damper_casadi import catalog

    path = problem_path(ref)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"problem file '{path}' is not valid TOML: {e}") from None
    allowed = {"problem", "lap", "road", "free", "fixed", "constraints", "solver"}
    bad = sorted(set(data) - allowed)
    if bad:
        raise ParameterError(f"problem file '{path}': unknown table(s) {', '.join(bad)}; allowed: {', '.join(sorted(allowed))}")
    pr = data.get("problem")
    if not isinstance(pr, dict):
        raise ParameterError(f"problem file '{path}': missing the [problem] table")
    for key in ("model",):
        if key not in pr:
            raise ParameterError(f"problem file '{path}': [problem] needs '{key}'")
    unknown = sorted(set(pr) - {"name", "description", "model", "params", "options"})
    if unknown:
        raise ParameterError(f"problem file '{path}': [problem] has unknown key(s) {', '.join(unknown)}")
    model = pr["model"]
    try:
        mod = catalog.model_module(model)
    except UnknownNameError as e:
        raise UnknownNameError(f"problem file '{path}': [problem] model: {e}") from None
    options = dict(pr.get("options", {}))
    allowed_opts = catalog.model_options(model)
    bad = sorted(set(options) - set(allowed_opts))
    if bad:
        raise ParameterError(
            f"problem file '{path}': [problem] options has unknown option(s) {', '.join(bad)} for model '{model}'; "
            f"options: {', '.join(allowed_opts)}"
        )
    specs = mod.PARAMETERS

    lap = data.get("lap", {})
    bad = sorted(set(lap) - {"source", "dt"})
    if bad:
        raise ParameterError(f"problem file '{path}': [lap] has unknown key(s) {', '.join(bad)}; allowed: source, dt")
    source = str(lap.get("source", "default"))
    if source not in LAP_SOURCES and not source.endswith(".csv"):
        raise ParameterError(
            f"problem file '{path}': [lap] source = {source!r}; allowed: {', '.join(LAP_SOURCES)} or a lap .csv path"
        )
    if source.endswith(".csv") and not Path(source).is_absolute():
        source = str(path.parent / source)
    dt = _si(path, "lap", "dt", lap.get("dt", "0.005 s"), _spec("dt", "time", "RK4 time step", "positive"))

    road = dict(data.get("road", {"kind": "iso8608"}))
    kind = road.get("kind", "iso8608")
    if kind not in ROAD_KINDS:
        raise ParameterError(f"problem file '{path}': [road] kind = {kind!r}; allowed: {', '.join(ROAD_KINDS)}")
    bad = sorted(set(road) - {"kind", "class", "seed", "amplitude"})
    if bad:
        raise ParameterError(f"problem file '{path}': [road] has unknown key(s) {', '.join(bad)}")
    if "amplitude" in road:
        road["amplitude"] = _si(path, "road", "amplitude", road["amplitude"],
                                _spec("amplitude", "length", "road noise amplitude", "positive"))

    free_t = data.get("free", {})
    if not free_t:
        raise ParameterError(f"problem file '{path}': [free] lists no parameter to fit")
    free = {}
    for name, spec in free_t.items():
        if name not in specs:
            raise ParameterError(
                f"problem file '{path}': [free] {name}: model '{model}' has no parameter '{name}'; "
                f"parameters: {', '.join(specs)}"
            )
        if not isinstance(spec, dict):
            raise ParameterError(f"problem file '{path}': [free] {name} must be a table {{ lower = ..., upper = ... }}")
        bad = sorted(set(spec) - {"lower", "upper", "initial"})
        if bad:
            raise ParameterError(f"problem file '{path}': [free] {name} has unknown key(s) {', '.join(bad)}")
        k = specs[name].kind
        got = {}
        for key, default, what in (("lower", 0.0, "lower bound"), ("upper", math.inf, "upper bound"),
                                   ("initial", None, "start value")):
            got[key] = _si(path, f"free.{name}", key, spec[key], _spec(key, k, f"{what} of {name}")) \
                if key in spec else default
        lo, hi, ini = got["lower"], got["upper"], got["initial"]
        if lo > hi:
            raise ParameterError(f"problem file '{path}': [free] {name}: lower bound {lo:g} exceeds upper bound {hi:g}")
        free[name] = (lo, hi, ini)
    fixed = {}
    for name, raw in data.get("fixed", {}).items():
        if name not in specs:
            raise ParameterError(f"problem file '{path}': [fixed] model '{model}' has no parameter '{name}'")
        fixed[name] = _si(path, "fixed", name, raw, specs[name])
    cons = data.get("constraints", {})
    bad = sorted(set(cons) - {"c2_le_c1", "wheel_travel"})
    if bad:
        raise ParameterError(f"problem file '{path}': [constraints] has unknown key(s) {', '.join(bad)}")
    travel = None
    if "wheel_travel" in cons:
        travel = _si(path, "constraints", "wheel_travel", cons["wheel_travel"],
                     _spec("wheel_travel", "length", "wheel travel limit", "positive"))
    sol = data.get("solver", {})
    bad = sorted(set(sol) - {"steps_per_interval", "hessian", "max_iter", "transcription"})
    if bad:
        raise ParameterError(f"problem file '{path}': [solver] has unknown key(s) {', '.join(bad)}")
    return ProblemSpec(
        path=path,
        name=str(pr.get("name", path.stem)),
        description=str(pr.get("description", "")),
        model=model,
        params=str(pr.get("params", catalog.DEFAULT_PARAMS)),
        options=options,
        lap_source=source,
        dt=float(dt),
        road=road,
        free=free,
        fixed=fixed,
        c2_le_c1=bool(cons.get("c2_le_c1", False)),
        wheel_travel=travel,
        steps_per_interval=int(sol.get("steps_per_interval", 50)),
        hessian=str(sol.get("hessian", "limited-memory")),
        max_iter=int(sol.get("max_iter", 200)),
        transcription=str(sol.get("transcription", "multiple_shooting")),
    )


# --- building -----------------------------------------------------------------------------


def make_lap(source: str, dt: float, lap_file: str | Path | None = None, quick: bool = False):
    """The lap of a problem: ``lap_file`` overrides the problem's source; ``quick`` cuts it short."""
    from damper_casadi.inputs import Lap, default_lap
    from damper_casadi.inputs.roads import slalom_lap

    if quick:
        dt = max(dt, QUICK_DT)
    if lap_file is not None:
        lap = Lap.from_csv(lap_file)
        if abs(lap.dt - dt) > 1e-9 * dt:
            lap = lap.resample(dt)
    elif source == "slalom":
        lap = slalom_lap(duration=QUICK_DURATION * 2 if quick else 20.0, dt=dt)
    elif source in ("default", "quick"):
        lap = default_lap(dt=dt)
        if source == "quick":
            quick = True
    else:
        lap = Lap.from_csv(source)
        if abs(lap.dt - dt) > 1e-9 * dt:
            lap = lap.resample(dt)
    if quick and lap.duration > QUICK_DURATION:
        lap = lap.window(0.0, QUICK_DURATION)
    return lap


def make_roads(road: dict, lap, model):
    """Wheel roads for a model from a problem's [road] table."""
    from damper_casadi.inputs.roads import flat, iso8608_profile, uniform_noise, wheel_roads

    names = model.dynamics.input_names
    if not any(n.startswith("road_") or n == "y" for n in names):
        return None
    kind = road.get("kind", "iso8608")
    seed = int(road.get("seed", 1))
    if kind == "none":
        return flat(lap)
    if kind == "uniform":
        if "amplitude" in road:
            return uniform_noise(lap, amplitude=float(road["amplitude"]), seed=seed)
        return uniform_noise(lap, seed=seed)  # the thesis's +/- 0.005 in
    v = model.values
    wheelbase = v.get("Lf", 0.78) + v.get("Lr", 0.74)
    width = (v["tf"] + v["tr"]) / 2 if "tf" in v else 2 * v.get("L", 0.62)
    length = lap.meta.get("track_length_m") or float(lap.travelled[-1] + wheelbase + 1.0)
    # the road's band stops well below the spatial Nyquist of the lap's samples
    n_max = min(3.0, 1.0 / (4.0 * max(float(np.max(lap.speed)), 1.0) * lap.dt))
    prof = iso8608_profile(length, str(road.get("class", "B")), seed=seed, band=(0.05, max(n_max, 0.1)),
                           track_width=width)
    return wheel_roads(lap, prof, wheelbase)


def build_problem(spec: ProblemSpec, lap_file=None, quick: bool = False, warm: dict | None = None,
                  fixed_extra: dict | None = None, compiled: bool | None = None):
    """A :class:`FitProblem` from a spec; ``warm`` gives start values, ``fixed_extra`` fixes more."""
    from damper_casadi.catalog import Model
    from damper_casadi.nlp.problem import FitProblem, FreeParameter

    model = Model.cached(spec.model, params=spec.params, **spec.options)
    lap = make_lap(spec.lap_source, spec.dt, lap_file, quick)
    roads = make_roads(spec.road, lap, model)
    fixed = dict(spec.fixed)
    fixed.update(fixed_extra or {})
    free = []
    for name, (lo, hi, ini) in spec.free.items():
        start = (warm or {}).get(name, ini)
        if start is not None:
            start = min(max(float(start), lo), hi)
        free.append(FreeParameter(name, lo, hi, start))
    for k in list(fixed):
        if k in spec.free:
            fixed.pop(k)
    return FitProblem(
        name=spec.name,
        model=model,
        free=tuple(free),
        lap=lap,
        roads=roads,
        fixed=fixed,
        steps_per_interval=max(1, int(round(spec.steps_per_interval * spec.dt / lap.dt))),
        c2_le_c1=spec.c2_le_c1,
        wheel_travel=spec.wheel_travel,
        hessian=spec.hessian,
        max_iter=spec.max_iter,
        transcription=spec.transcription,
        compiled=compiled,
        description=spec.description,
    )

