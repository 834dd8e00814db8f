"""Topology search: which strut network (and whole-car device) is best for this car and lap.

Two stages (see ``damper-casadi search``):

1. **Linear screen.** Every candidate's free values (its dampers' slopes with the linear law,
   inertances, extra springs, anti-roll bars) minimise a random-road measure of the linearised
   car: RMS body acceleration (``comfort``), RMS dynamic tyre load (``road_holding``) or RMS
   suspension travel (``travel``), averaged as mean squares over the tyres or static springs.
   The measure is ``tr(C P C')`` with ``A P + P A' + W G G' = 0`` (the road model of
   :mod:`damper_casadi.analysis.random_road`), its gradient exact by the adjoint Lyapunov
   equation (``A' Q + Q A + C'C = 0``, ``dJ = 2 tr(Q dA P) + 2 tr(dC P C')``) with ``dA`` from
   CasADi, minimised by L-BFGS-B from the geometric middle of the bounds and Sobol starts.
2. **Lap fit.** The best ``K`` and the conventional strut, fitted by the nonlinear lap NLP of
   a problem file (its lap, road, objective, solver and damper law; the problem's own free
   parameters keep their bounds, the strut's new ones get the search's), started from the
   screen's optimum, in parallel (local processes or Dask), resumable through a journal keyed
   by the definition's hash.

Each candidate is a set of model options (``strut`` of the quarter car; ``strut_front``,
``strut_rear``, ``heave_front``, ``heave_rear``, ``anti_roll_bars`` of the full car), so every
candidate is an ordinary model: modes, root loci, fits and export-c take it unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from damper_casadi.errors import DamperCasadiError
from damper_casadi.inputs.lap import write_atomic
from damper_casadi.symbolic.networks import NetworkError, enumerate_networks, parse
from damper_casadi.textfile import check_keys, finite_json

MEASURES = {"comfort": ("RMS body acceleration", "m/s^2"),
            "road_holding": ("RMS dynamic tyre load", "N"),
            "travel": ("RMS suspension travel", "m")}
#: where a network goes, per base model: option names it sets
PLACES = {"corner": ("strut",), "front": ("strut_front",), "rear": ("strut_rear",),
          "both": ("strut_front", "strut_rear"), "heave_front": ("heave_front",),
          "heave_rear": ("heave_rear",), "heave_both": ("heave_front", "heave_rear")}
ARB_PLACES = ("arb_front", "arb_rear", "arb_both")
BOUND_KINDS = ("damping", "inertance", "stiffness", "torsional_stiffness")
DEFAULT_BOUNDS = {"damping": (100.0, 1e5), "inertance": (0.0, 1000.0), "stiffness": (1e3, 1e7),
                  "torsional_stiffness": (0.0, 1e5)}


class SearchError(DamperCasadiError):
    """A search file or option that cannot be run."""


def searches_dir() -> Path:
    from damper_casadi.fit.problem_file import problems_dir

    return problems_dir() / "searches"


def search_names() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in searches_dir().glob("*.toml") if not p.stem.startswith("_")))


def search_path(ref) -> Path:
    from damper_casadi.catalog import bundled_or_file

    return bundled_or_file(ref, searches_dir(), search_names(), "search file", "search", "bundled searches")


@dataclass(frozen=True)
class Candidate:
    """One candidate car: a label and the model options that make it."""

    label: str
    options: tuple  # (option, value) pairs set on top of the base options
    conventional: bool = False
    arb: tuple = ()  # axles ("f", "r") whose anti-roll bar is free (the other's is 0)


@dataclass(frozen=True)
class SearchSpec:
    """A read, checked search file (:func:`load_search`); values in SI."""

    path: Path
    name: str
    description: str
    model: str
    params: str
    options: dict
    fixed: dict  # SI values replacing the set's
    places: tuple
    networks: tuple  # Network
    bounds: dict  # kind -> (lo, hi) SI
    node_mass: float
    measure: str
    road_class: str
    speed: float
    starts: int
    problem: str | None  # the lap problem of the short list
    short_list: int
    lap_starts: int
    overrides: dict = field(default_factory=dict)

    @property
    def screen_only(self) -> bool:
        return self.problem is None

    def candidates(self) -> list[Candidate]:
        """The conventional strut first, then every network at every place (and the bars)."""
        out = [Candidate("conventional", self._conventional_options(), True)]
        seen = {"conventional"}
        for place in self.places:
            if place in ARB_PLACES:
                axles = {"arb_front": ("f",), "arb_rear": ("r",), "arb_both": ("f", "r")}[place]
                out.append(Candidate(place.replace("_", " "), (("anti_roll_bars", True),), arb=axles))
                continue
            for net in self.networks:
                if net.is_conventional and not place.startswith("heave"):
                    continue
                label = net.text if place == "corner" else f"{place.replace('_', ' ')}: {net.text}"
                if label in seen:
                    continue
                seen.add(label)
                opts = dict(self._conventional_options())
                opts.update({o: net.text for o in PLACES[place]})
                out.append(Candidate(label, tuple(sorted(opts.items()))))
        return out

    def _conventional_options(self) -> tuple:
        if "corner" in self.places:
            return (("strut", "c"),)
        return ()

    def free_of(self, cand: Candidate, model) -> dict:
        """name -> (lower, upper) of a screen candidate's free parameters."""
        out = {}
        for name, spec in model.specs.items():
            kind = spec.kind
            if kind == "damping":
                out[name] = self.bounds["damping"]
            elif kind == "inertance" and name not in self.fixed:
                out[name] = self.bounds["inertance"]
            elif kind == "stiffness" and _is_strut_spring(name):
                out[name] = self.bounds["stiffness"]
            elif kind == "torsional_stiffness" and name in ("karb_f", "karb_r") and name[-1] in cand.arb:
                out[name] = self.bounds["torsional_stiffness"]
        return out

    def definition_hash(self) -> str:
        """What every row depends on: the search file, the lap problem and the files it reads."""
        from damper_casadi.fit.problem_file import content_digest, input_files

        h = hashlib.sha256()
        # the search file, a model file it names, its parameter file and that file's base chain
        h.update(content_digest(input_files(SimpleNamespace(path=self.path, model=self.model, params=self.params,
                                                            lap_source="", objective=None))))
        h.update(json.dumps({"fixed": self.fixed, "overrides": self.overrides, "networks": [n.text for n in self.networks],
                             "measure": self.measure}, sort_keys=True, default=str).encode())
        if self.problem:
            from damper_casadi.fit.problem_file import load_problem_spec

            h.update(content_digest(input_files(load_problem_spec(self.problem))))
        return h.hexdigest()[:16]


def _sibling(name: str, have) -> str | None:
    """The parameter of the axle's own damper that a strut's second damper or a heave
    element's damper takes a knee velocity from (``vtf_2``, ``vthf`` -> ``vtf``)."""
    import re

    m = re.fullmatch(r"(vt|vk)(h?)([fr]?)(_bump|_reb)?(_[0-9]+)?", name)
    if not m:
        return None
    for cand in (f"{m.group(1)}{m.group(3)}{m.group(4) or ''}", f"{m.group(1)}{m.group(4) or ''}"):
        if cand != name and cand in have:
            return cand
    return None


def _is_strut_spring(name: str) -> bool:
    import re

    return re.fullmatch(r"k[0-9]+(f|r|hf|hr)?", name) is not None


def _only(path: Path, table: str, got: dict, allowed) -> None:
    """Refuse keys of ``[table]`` other than ``allowed``, naming them and what is allowed."""
    check_keys(got, sorted(allowed), f"{path}: [{table}]", SearchError)


def _option_value(option: str, name: str, raw, specs: dict, where: str) -> float:
    """A command line's value of parameter ``name`` (``--set``, ``--at``) in SI, checked
    against its kind in ``specs``; errors name the option, the parameter and ``where``."""
    if name not in specs:
        raise SearchError(f"{option} {name}: not a parameter of {where}; parameters: {', '.join(specs)}")
    table = option.lstrip("-")
    try:
        return _quantity(Path(option), table, name, raw, specs[name].kind)
    except DamperCasadiError as e:
        raise SearchError(str(e).replace(f"{option}: [{table}] ", f"{option} ")) from None


def _quantity(path: Path, table: str, key: str, raw, kind: str) -> float:
    """One non-negative value with its unit in SI, as a problem file's (errors name the file,
    the table and key, and the kind)."""
    from damper_casadi.fit.problem_file import _si, _spec

    return _si(path, table, key, raw, _spec(key, kind, key, "nonnegative"))


def _bounds(path: Path, table: dict) -> dict:
    out = dict(DEFAULT_BOUNDS)
    for kind, raw in table.items():
        if kind not in BOUND_KINDS:
            raise SearchError(f"{path}: [bounds] {kind}: unknown kind; allowed: {', '.join(BOUND_KINDS)}")
        if not (isinstance(raw, list) and len(raw) == 2):
            raise SearchError(f"{path}: [bounds] {kind} = {raw!r}: give [lower, upper] with units, "
                              f"e.g. [\"100 N*s/m\", \"1e5 N*s/m\"]")
        lo, hi = (_quantity(path, "bounds", kind, v, kind) for v in raw)
        if not (0 <= lo < hi and math.isfinite(hi)):
            raise SearchError(f"{path}: [bounds] {kind} = {raw!r}: need 0 <= lower < upper")
        out[kind] = (lo, hi)
    return out


def load_search(ref, networks: str | None = None, measure: str | None = None, sets: dict | None = None,
                screen_only: bool = False) -> SearchSpec:
    """Read and check a search file (a bundled search's name or a path); ``networks``
    (comma-separated), ``measure`` and ``sets`` (``--set`` NAME=VALUE strings) override it."""
    path = search_path(ref)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SearchError(f"{path}: not valid TOML: {e}") from None
    check_keys(data, sorted({"search", "networks", "bounds", "screen", "lap", "fixed"}), f"{path}", SearchError,
               "table(s)")
    s, src, opts, params = _search_table(path, data)
    places, node_mass = _places(path, s, src)
    uniq = _networks_table(path, data, networks)
    sc, lap = data.get("screen", {}), data.get("lap", {})
    for tname, t in (("screen", sc), ("lap", lap), ("bounds", data.get("bounds", {}))):
        if not isinstance(t, dict):
            raise SearchError(f"{path}: [{tname}] must be a table")
    meas, speed, starts, road_class = _screen_table(path, sc, measure)
    problem, short, lap_starts = _lap_table(path, lap, screen_only)
    fixed = _fixed_table(path, data, src, sets)
    return SearchSpec(path=path, name=s["name"], description=str(s.get("description", "")), model=src.ref,
                      params=params, options=dict(opts), fixed=fixed,
                      places=tuple(places), networks=tuple(uniq), bounds=_bounds(path, data.get("bounds", {})),
                      node_mass=node_mass, measure=meas, road_class=road_class, speed=speed, starts=starts,
                      problem=problem, short_list=short, lap_starts=lap_starts, overrides=dict(sets or {}))


def _search_table(path: Path, data: dict):
    """[search]: its name, the model (and its options, the ones the search does not set) and
    the parameter set: ``(table, model source, options, params)``."""
    from damper_casadi.catalog import parameter_set_names, resolve_model
    from damper_casadi.fit.problem_file import _problem_name

    s = data.get("search")
    if not isinstance(s, dict):
        raise SearchError(f"{path}: no [search] table (name, model, params, places)")
    _only(path, "search", s, {"name", "description", "model", "params", "options", "places", "node_mass"})
    for k in ("name", "model"):
        if not isinstance(s.get(k), str) or not s.get(k):
            raise SearchError(f"{path}: [search] {k} must be a non-empty string")
    try:
        _problem_name(path, {"name": s["name"]})  # it names files: the same rule as a problem's
    except DamperCasadiError:
        raise SearchError(f"search file '{path}': [search] name = {s['name']!r}: allowed are letters, digits, "
                          f"spaces, '_', '-' and '.', starting with a letter (it names the output files), no "
                          f"'..'") from None
    src = resolve_model(s["model"], relative_to=path.parent)
    opts = s.get("options", {})
    if not isinstance(opts, dict):
        raise SearchError(f"{path}: [search] options must be a table")
    set_by_search = sorted(set(opts) & {"strut", "strut_front", "strut_rear", "heave_front", "heave_rear",
                                        "anti_roll_bars", "damper", "inerters"})
    if set_by_search:
        raise SearchError(f"{path}: [search] options {', '.join(set_by_search)}: the search sets them itself "
                          f"(the struts from [networks] and places, the damper law from the lap problem)")
    src.check_options(opts)
    params = s.get("params", "unm_fsae_2007")
    if not isinstance(params, str) or not params:
        raise SearchError(f"{path}: [search] params = {params!r}: a bundled parameter set's name or a file's path")
    if params not in parameter_set_names() and not Path(params).is_absolute():
        params = str((path.parent / params).resolve())  # a file beside the search file, as a problem's
    if not isinstance(s.get("description", ""), str):
        raise SearchError(f"{path}: [search] description must be a string")
    return s, src, opts, params


def _places(path: Path, s: dict, src) -> tuple[list, float]:
    """[search] places (each needing its model options) and node_mass [kg]."""
    places = s.get("places", ["corner"])
    allowed_places = tuple(PLACES) + ARB_PLACES
    if not (isinstance(places, list) and places and all(isinstance(p, str) for p in places)):
        raise SearchError(f"{path}: [search] places must be a list such as [\"both\"]; allowed: "
                          f"{', '.join(allowed_places)}")
    model_opts = src.options()
    for p in places:
        if p not in allowed_places:
            raise SearchError(f"{path}: [search] places: {p!r}; allowed: {', '.join(allowed_places)}")
        need = ("anti_roll_bars",) if p in ARB_PLACES else PLACES[p]
        missing = [o for o in need if o not in model_opts]
        if missing:
            raise SearchError(f"{path}: place {p!r} needs model option(s) {', '.join(missing)}, which "
                              f"{src.where} lacks (its options: {', '.join(model_opts) or 'none'})")
    node_mass = _quantity(path, "search", "node_mass", s.get("node_mass", "0.5 kg"), "mass")
    if not node_mass > 0:
        raise SearchError(f"{path}: [search] node_mass must be positive (a massless node has no dynamics of its own)")
    return places, node_mass


def _networks_table(path: Path, data: dict, networks: str | None) -> list:
    """[networks] (or ``--networks``): the strut networks, each once, the conventional damper
    first where the list lacks it."""
    nt = data.get("networks", {})
    if not isinstance(nt, dict):
        raise SearchError(f"{path}: [networks] must be a table (list = [...] or dampers/inerters/springs)")
    _only(path, "networks", nt, {"list", "dampers", "inerters", "springs"})
    if networks is not None:
        try:
            nets = [parse(t.strip()) for t in str(networks).split(",") if t.strip()]
        except NetworkError as e:
            raise SearchError(f"--networks: {e}") from None
        if not nets:
            raise SearchError("--networks is empty; give e.g. \"c,c|b,(c|b)-k1\"")
    else:
        if "list" in nt and not (isinstance(nt["list"], list) and nt["list"]):
            raise SearchError(f"{path}: [networks] list must be a non-empty list of strut strings")
        try:
            nets = [parse(t) for t in nt["list"]] if "list" in nt else \
                enumerate_networks(nt.get("dampers", 1), nt.get("inerters", 1), nt.get("springs", 1))
        except NetworkError as e:
            raise SearchError(f"{path}: {e}") from None
    uniq = list(dict.fromkeys(nets))
    if not any(n.is_conventional for n in uniq):
        uniq.insert(0, parse("c"))
    return uniq


def _screen_table(path: Path, sc: dict, measure: str | None):
    """[screen]: ``(measure, speed [m/s], starts, road class)``."""
    from damper_casadi.inputs.roads import class_gd_n0

    _only(path, "screen", sc, {"measure", "class", "speed", "starts"})
    meas = measure or sc.get("measure", "comfort")
    if not isinstance(meas, str) or meas not in MEASURES:
        raise SearchError(f"{path}: measure {meas!r}; allowed: {', '.join(MEASURES)}")
    speed = _quantity(path, "screen", "speed", sc.get("speed", "20 m/s"), "velocity")
    if not speed > 0:
        raise SearchError(f"{path}: [screen] speed must be positive")
    starts = sc.get("starts", 4)
    if not isinstance(starts, int) or isinstance(starts, bool) or starts < 0:
        raise SearchError(f"{path}: [screen] starts = {starts!r}: a whole number >= 0 (Sobol starts beside the middle "
                          f"of the bounds)")
    road_class = sc.get("class", "B")
    if not isinstance(road_class, str):
        raise SearchError(f"{path}: [screen] class = {road_class!r}: an ISO 8608 class letter such as \"B\"")
    try:
        class_gd_n0(road_class)
    except DamperCasadiError as e:
        raise SearchError(f"{path}: [screen] class: {e}") from None
    return meas, speed, starts, road_class


def _lap_table(path: Path, lap: dict, screen_only: bool):
    """[lap]: ``(problem or None, short_list, starts)``: the lap problem the short list is fitted on."""
    from damper_casadi.fit.problem_file import problem_names

    _only(path, "lap", lap, {"problem", "short_list", "starts"})
    problem = lap.get("problem")
    if problem is not None and (not isinstance(problem, str) or not problem):
        raise SearchError(f"{path}: [lap] problem = {problem!r}: a bundled problem's name or a problem file's path")
    if problem is not None and problem not in problem_names():
        pp = Path(problem)
        problem = str(pp if pp.is_absolute() else (path.parent / pp).resolve())
        if not Path(problem).is_file():
            raise SearchError(f"{path}: [lap] problem {lap['problem']!r} is neither a bundled problem nor a file")
    if screen_only:
        problem = None
    short = lap.get("short_list", 3)
    lap_starts = lap.get("starts", 0)
    for k, v in (("short_list", short), ("starts", lap_starts)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise SearchError(f"{path}: [lap] {k} = {v!r}: a whole number >= 0")
    return problem, short, lap_starts


def _fixed_table(path: Path, data: dict, src, sets: dict | None) -> dict:
    """[fixed] and ``--set``: parameter values [SI] of the car."""
    fixed = {}
    ft = data.get("fixed", {})
    if not isinstance(ft, dict):
        raise SearchError(f"{path}: [fixed] must be a table of NAME = \"value unit\"")
    specs = dict(src.parameters)
    for k, raw in ft.items():
        if k not in specs:
            raise SearchError(f"{path}: [fixed] {k}: not a parameter of {src.where}; parameters: {', '.join(specs)}")
        fixed[k] = _quantity(path, "fixed", k, raw, specs[k].kind)
    for k, raw in (sets or {}).items():
        fixed[k] = _option_value("--set", k, raw, specs, src.where)
    return fixed


# --- models of candidates ----------------------------------------------------------------


def base_values(spec: SearchSpec, options: dict) -> dict:
    """The parameter set's values [SI] for the base model with ``options`` (the conventional
    strut's parameters included), with the search's fixed values."""
    from damper_casadi.catalog import load_parameters, resolve_model

    src = resolve_model(spec.model)
    conv = {k: v for k, v in options.items() if k not in ("strut_front", "strut_rear", "heave_front", "heave_rear")}
    if "strut" in conv:
        conv["strut"] = "c"
    conv["anti_roll_bars"] = False if "anti_roll_bars" in src.options() else None
    conv = {k: v for k, v in conv.items() if v is not None}
    vals = dict(load_parameters(src, spec.params, **conv).values)
    vals.update(spec.fixed)
    return vals


def candidate_model(spec: SearchSpec, cand: Candidate, damper: str = "linear", extra_options: dict | None = None,
                    start: dict | None = None, values: dict | None = None):
    """The candidate as a :class:`Model`: the base model built with the candidate's options,
    the set's values, each new parameter at ``start`` (or the middle of its bounds)."""
    from damper_casadi.catalog import Model, resolve_model

    src = resolve_model(spec.model)
    opts = dict(spec.options)
    opts.update(extra_options or {})
    opts.update(dict(cand.options))
    if "damper" in src.options():
        opts["damper"] = damper
    if "inerters" in src.options():
        opts["inerters"] = False
    top = src.make_topology(**opts)
    base = dict(values) if values is not None else base_values(spec, {**opts, "damper": damper})
    used = [s.name for s in top.parameter_symbols]
    roles = top.parameter_roles()
    vals = {}
    for k in used:
        if start and k in start:
            vals[k] = float(start[k])
        elif k in ("karb_f", "karb_r") and k[-1] not in cand.arb:
            vals[k] = 0.0
        elif k == "m_node":
            vals[k] = spec.node_mass
        elif k in base:
            vals[k] = base[k]
        else:
            kind = roles.get(k, "stiffness" if _is_strut_spring(k) else None)
            lo, hi = spec.bounds.get(kind, (None, None))
            if lo is None:
                # a knee velocity of a second damper or a heave element: the axle damper's
                first = _sibling(k, base)
                if first:
                    vals[k] = base[first]
                    continue
                raise SearchError(f"candidate {cand.label!r}: no value for parameter {k!r} ({kind or 'unknown kind'})")
            vals[k] = math.sqrt(lo * hi) if lo > 0 else hi / 10
    name = f"{src.name}_candidate"
    specs = dict(src.parameters)
    return Model.from_topology(top, vals, name=name, specs={k: v for k, v in specs.items() if k in used}), opts


# --- the linear screen -----------------------------------------------------------------


#: up to this many states (car and road filter) a screen solves its Lyapunov equations as one
#: Kronecker-product linear system (one LU for the covariance and the adjoint), above it by
#: Bartels-Stewart (scipy.linalg.solve_continuous_lyapunov)
KRONECKER_MAX_STATES = 12


def lyapunov(A: np.ndarray, Q: np.ndarray, method: str = "auto"):
    """``P`` with ``A P + P A^T = Q``, and a function giving ``X`` with ``A^T X + X A = R``
    (the adjoint equation of the gradient) from the same factorisation.

    ``method``: ``"auto"`` solves a system of at most :data:`KRONECKER_MAX_STATES` states as
    the linear system ``(I (x) A + A (x) I) vec P = vec Q`` (one LU, used transposed for the
    adjoint), refined twice against the equation's own residual; larger ones, and
    ``"schur"``, by Bartels-Stewart (``scipy.linalg.solve_continuous_lyapunov``). On the
    quarter car with a 1e7 N/m series spring (poles from 6e-4 to 3.6e3 rad/s) the refined
    Kronecker solution is 2.5e-14 from a 40-digit one, Bartels-Stewart's 3.5e-9
    (``tests/test_topology_search.py``).
    """
    import scipy.linalg

    m = A.shape[0]
    if method == "schur" or m > KRONECKER_MAX_STATES:
        return (scipy.linalg.solve_continuous_lyapunov(A, Q),
                lambda R: scipy.linalg.solve_continuous_lyapunov(A.T, R))
    eye = np.eye(m)
    lu = scipy.linalg.lu_factor(np.kron(eye, A) + np.kron(A, eye), check_finite=False)

    def refined(rhs: np.ndarray, trans: int, symmetric: bool) -> np.ndarray:
        """Two solves with the one LU, each of the residual left by the last (``trans``: the
        transposed system, the adjoint ``A^T X + X A``)."""
        At = A.T if trans else A
        X = np.zeros((m, m))
        for _ in range(2):
            res = rhs - (At @ X + X @ At.T)
            X = X + scipy.linalg.lu_solve(lu, res.ravel(order="F"), trans=trans,
                                          check_finite=False).reshape(m, m, order="F")
            if symmetric:
                X = (X + X.T) / 2
        return X

    return refined(Q, 0, True), lambda R: refined(R, 1, False)


class Screen:
    """The linear random-road measure of one candidate model and its exact gradient.

    ``lyapunov``: ``"auto"`` (a Kronecker linear system up to :data:`KRONECKER_MAX_STATES`
    states, else Bartels-Stewart) or ``"schur"`` (always Bartels-Stewart).
    """

    lyapunov: str = "auto"

    def __init__(self, model, measure: str, road_class: str, speed: float, free: list[str], filter_hz: float = 1e-4):
        import casadi as ca

        from damper_casadi.analysis.random_road import (
            default_road_model,
            road_inputs_of,
            road_intensity,
            road_subsystem,
        )
        from damper_casadi.symbolic import Spring, Tyre

        self.model = model
        self.measure = measure
        self.free = list(free)
        dyn = model.dynamics
        nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
        x = ca.SX.sym("x", nx)
        u = ca.SX.sym("u", nu)
        p = ca.SX.sym("p", npar)
        f = dyn.rhs(x, u, p)
        y = dyn.outputs(x, u, p)
        A, B, C, D = ca.jacobian(f, x), ca.jacobian(f, u), ca.jacobian(y, x), ca.jacobian(y, u)
        idx = [list(dyn.param_names).index(n) for n in self.free]
        pf = ca.vertcat(*[p[i] for i in idx]) if idx else ca.SX.zeros(0, 1)
        blocks = [ca.vec(A), ca.vec(B), ca.vec(C), ca.vec(D)]
        jac = [ca.jacobian(b, pf) for b in blocks]
        # one dense output (one conversion to NumPy per evaluation, not eight)
        self._f = ca.Function("screen", [x, u, p], [ca.densify(ca.vertcat(*blocks, *[ca.vec(j) for j in jac]))])
        self.nx, self.nu, self.ny = nx, nu, y.shape[0]
        self.p0 = np.array(dyn.parameter_vector(model.values), dtype=float)
        self.idx = idx
        top = model.topology
        road = road_inputs_of(SimpleNamespace(input_names=dyn.input_names), model)
        self.ridx = [dyn.input_names.index(r) for r in road]
        rm = default_road_model(road)
        self.W = road_intensity(road_class, speed)
        Ar, Gr, Cr, _ = road_subsystem(road, filter_hz, rm, model, speed, road_class)
        self.Ar, self.Gr, self.Cr = Ar, Gr, Cr
        n = len(top.coordinates)
        self.n = n
        # the measure's rows: (source, index) with source "acc" (a coordinate's acceleration
        # row of A/B) or "out" (an output row of C/D)
        names = list(dyn.output_names)
        if measure == "comfort":
            roles = [c.role for c in top.coordinates]
            if roles.count("heave") != 1:
                raise SearchError(f"measure 'comfort' needs one heave coordinate in model '{model.name}'")
            self.rows = [("acc", n + roles.index("heave"))]
        elif measure == "road_holding":
            self.rows = [("out", names.index(f"{e.name}.load")) for e in top.elements if isinstance(e, Tyre)]
        else:
            self.rows = [("out", names.index(f"{e.name}.deflection")) for e in top.elements
                         if isinstance(e, Spring) and not e.angular and (e.name == "spring" or e.name.startswith("spring_"))]
        if not self.rows:
            raise SearchError(f"measure {measure!r}: model '{model.name}' has nothing to measure")

    def _mats(self, pvec):
        nx, nu, ny, k = self.nx, self.nu, self.ny, len(self.idx)
        flat = np.asarray(self._f(np.zeros(nx), np.zeros(nu), pvec), dtype=float).ravel()
        shapes = [(nx, nx), (nx, nu), (ny, nx), (ny, nu)]
        shapes += [(r, c, k) for r, c in shapes]
        out, at = [], 0
        for shape in shapes:
            size = int(np.prod(shape))
            out.append(flat[at:at + size].reshape(shape, order="F"))
            at += size
        return tuple(out)

    def set_values(self, values: dict) -> None:
        """Replace fixed parameters' values (SI) of the model's set, e.g. the static spring of
        a screen at several stiffnesses: the candidate's functions are built once."""
        names = list(self.model.dynamics.param_names)
        for k, v in values.items():
            self.p0[names.index(k)] = float(v)

    def _rows(self, A, B, C, D):
        Cm = np.array([A[i] if src == "acc" else C[i] for src, i in self.rows])
        Dm = np.array([B[i] if src == "acc" else D[i] for src, i in self.rows])
        return Cm, Dm[:, self.ridx]

    def evaluate(self, values: dict, gradient: bool = True):
        """``(J, dJ/dfree)``: the measure's mean square [unit^2] and its gradient."""

        pvec = self.p0.copy()
        for n, i in zip(self.free, self.idx):
            pvec[i] = values[n]
        A, B, C, D, dA, dB, dC, dD = self._mats(pvec)
        if not np.all(np.isfinite(A)):
            return math.inf, None
        ev = np.linalg.eigvals(A)
        if np.max(ev.real) >= -1e-9 * max(1.0, np.max(np.abs(ev))):
            return math.inf, None
        nx, nr = self.nx, self.Ar.shape[0]
        Br = B[:, self.ridx]
        Aa = np.zeros((nx + nr, nx + nr))
        Aa[:nx, :nx] = A
        Aa[:nx, nx:] = Br @ self.Cr
        Aa[nx:, nx:] = self.Ar
        G = np.vstack([np.zeros((nx, self.Gr.shape[1])), self.Gr])
        Cm, Dm = self._rows(A, B, C, D)
        Ca = np.hstack([Cm, Dm @ self.Cr]) / math.sqrt(len(self.rows))
        # positions measured from where the road would hold them statically (q - S h): the
        # same variance (a similarity transform), but the measure no longer takes the
        # difference of the wandering road heights' huge variances (the high-pass filter's
        # pole is slow), which cost the Lyapunov solution most of its digits. J does not
        # depend on the transform, so holding it fixed at this point keeps the gradient exact.
        n = self.n
        S = -np.linalg.solve(A[n:, :n], Br[n:])
        T = np.eye(nx + nr)
        T[:n, nx:] = -S @ self.Cr
        Ti = np.eye(nx + nr)
        Ti[:n, nx:] = S @ self.Cr
        Aa, G, Ca = T @ Aa @ Ti, T @ G, Ca @ Ti
        P, solve_adjoint = lyapunov(Aa, -self.W * (G @ G.T), self.lyapunov)
        J = float(np.trace(Ca @ P @ Ca.T))
        if not gradient:
            return J, None
        Q = solve_adjoint(-(Ca.T @ Ca))
        # dJ/dp_j = 2 tr(Q dAa_j P) + 2 tr(Ca P dCa_j^T), every j at once: with dAa_j = T X_j Ti
        # (X_j nonzero in the car's rows only), tr(Q T X_j Ti P) = sum((Ti P Q T)^T * X_j)
        ridx = self.ridx
        X = np.concatenate([dA, np.einsum("irj,rs->isj", dB[:, ridx, :], self.Cr)], axis=1)   # (nx, m, k)
        Mt = (Ti @ P @ Q @ T).T[:nx]
        sel = [(dA if src == "acc" else dC)[i] for src, i in self.rows]
        seld = [(dB if src == "acc" else dD)[i][ridx] for src, i in self.rows]
        dCa = np.concatenate([np.stack(sel), np.einsum("qrj,rs->qsj", np.stack(seld), self.Cr)], axis=1)
        dCa = np.einsum("qsj,st->qtj", dCa, Ti) / math.sqrt(len(self.rows))
        g = 2 * np.einsum("ab,abj->j", Mt, X) + 2 * np.einsum("qt,qtj->j", Ca @ P, dCa)
        return J, g


def _transform(lo: float, hi: float):
    """(to, back, dback) of a bounded parameter: logarithmic above a positive lower bound,
    linear (scaled by the upper bound) from zero, so that 0 itself can be the optimum."""
    if lo > 0:
        return (lambda v: math.log(v)), (lambda t: math.exp(t)), (lambda t: math.exp(t)), (math.log(lo), math.log(hi))
    return (lambda v: v / hi), (lambda t: t * hi), (lambda t: hi), (0.0, 1.0)


def screen_candidate(screen: Screen, bounds: dict, starts: int = 4, seed: int = 0) -> dict:
    """Minimise the screen's measure over ``bounds`` (name -> (lo, hi)) from the middle of
    the bounds and ``starts`` Sobol points; the best local optimum with its RMS."""
    import scipy.optimize
    import scipy.stats

    names = list(bounds)
    tr = [_transform(*bounds[n]) for n in names]
    box = [t[3] for t in tr]

    def values(z):
        return {n: min(max(t[1](zi), bounds[n][0]), bounds[n][1]) for n, t, zi in zip(names, tr, z)}

    def f(z):
        J, g = screen.evaluate(values(z))
        if not math.isfinite(J):
            return 1e300, np.zeros(len(z))
        return J, g * np.array([t[2](zi) for t, zi in zip(tr, z)])

    if not names:
        J, _ = screen.evaluate({}, gradient=False)
        return {"params": {}, "mean_square": J, "value": math.sqrt(J) if math.isfinite(J) else math.inf,
                "status": "fixed" if math.isfinite(J) else "unstable", "starts": 0, "at_bound": {}}
    mids = [np.array([(a + b) / 2 for a, b in box])]
    if starts:
        sob = scipy.stats.qmc.Sobol(len(names), seed=seed).random(max(1, 2 ** math.ceil(math.log2(starts))))[:starts]
        mids += [np.array([a + s * (b - a) for (a, b), s in zip(box, row)]) for row in sob]
    best = None
    for z0 in mids:
        r = scipy.optimize.minimize(f, z0, jac=True, method="L-BFGS-B", bounds=box,
                                    options={"maxiter": 500, "ftol": 1e-15, "gtol": 1e-12})
        if best is None or r.fun < best.fun:
            best = r
    def projected(z):
        """Each parameter's elasticity ``v dJ/dv`` (zero where a bound holds it), in units of J."""
        _, g = f(z)
        v = values(z)
        dv = [gi / t[2](zi) for gi, t, zi in zip(g, tr, z)]  # dJ/dv
        return [0.0 if (zi <= a + 1e-7 * (b - a) and gi > 0) or (zi >= b - 1e-7 * (b - a) and gi < 0)
                else dvi * v[n] for gi, dvi, zi, (a, b), n in zip(g, dv, z, box, names)]

    # optimality: no parameter's elasticity above 1e-4 of J (a 1 % change of any one changes J
    # by less than 1e-6 of itself, to first order; the gradient's own noise is about 1e-5 on the
    # full car). L-BFGS-B's line search may stop 'ABNORMAL' short of it in a narrow valley; a
    # fresh start from its last point (its curvature memory dropped) then goes on
    pg = projected(best.x)
    for _ in range(5):
        if not (best.fun > 0 and max(abs(x) for x in pg) > 1e-7 * best.fun):
            break
        r = scipy.optimize.minimize(f, best.x, jac=True, method="L-BFGS-B", bounds=box,
                                    options={"maxiter": 500, "ftol": 1e-15, "gtol": 1e-12})
        if r.fun > best.fun:
            break
        best = r
        pg = projected(best.x)
    if best.fun > 0 and max(abs(x) for x in pg) > 1e-4 * best.fun:
        # still short of stationary: a truncated-Newton polish (its own line search)
        r = scipy.optimize.minimize(f, best.x, jac=True, method="TNC", bounds=box,
                                    options={"maxfun": 2000, "ftol": 0.0, "xtol": 0.0, "gtol": 1e-12})
        if r.fun <= best.fun:
            best = r
            pg = projected(best.x)
    v = values(best.x)
    J = float(best.fun)
    stationary = J > 0 and max(abs(x) for x in pg) <= 1e-4 * J
    at = {}
    for n, (a, b), zi in zip(names, box, best.x):
        span = b - a
        if abs(zi - a) < 1e-5 * span:
            at[n] = "lower"
        elif abs(zi - b) < 1e-5 * span:
            at[n] = "upper"
    ok = J < 1e299
    return {"params": {k: float(x) for k, x in v.items()}, "mean_square": J, "value": math.sqrt(J) if ok else math.inf,
            "status": "optimal" if ok and (best.success or stationary) else
            ("unstable" if not ok else f"not stationary: {best.message}"),
            "projected_gradient": float(max(abs(x) for x in pg) / J) if ok else float("nan"),
            "starts": len(mids), "at_bound": at}


def run_screen(spec: SearchSpec, progress=None) -> list[dict]:
    """Screen every candidate; rows ranked by the measure (best first), each with the
    undamped modes of its optimum."""
    return run_screen_at(spec, [{}], progress)[0]


def run_screen_at(spec: SearchSpec, points: list[dict], progress=None) -> list[list[dict]]:
    """The screen of every candidate at each of ``points`` (each a dict of fixed parameter
    values [SI] replacing the set's, e.g. the static spring ``{"k": 40e3}``): one ranked row
    list per point, as :func:`run_screen`'s. Each candidate's model and linear functions are
    built once and evaluated at every point."""
    linear = _linear_options(spec)
    cands = spec.candidates()
    # the set's values, read once (the candidates' own parameters are free)
    opts = {**spec.options, **dict(cands[0].options), **(linear or {})}
    if "damper" in _model_options(spec):
        opts["damper"] = "linear"
    values = base_values(spec, opts)
    points = [dict(p) for p in points] or [{}]
    per_point: list[list[dict]] = [[] for _ in points]
    for cand in cands:
        base = {"network": cand.label, "options": dict(cand.options), "conventional": cand.conventional,
                "measure": spec.measure}

        def failed(e: DamperCasadiError) -> dict:
            return {**base, "params": {}, "value": math.inf, "status": f"error: {e}", "at_bound": {}, "units": {}}

        try:
            model, _ = candidate_model(spec, cand, damper="linear", extra_options=linear, values=values)
            bounds = spec.free_of(cand, model)
            held = sorted(set(bounds) & {k for p in points for k in p})
            sc = None if held else Screen(model, spec.measure, spec.road_class, spec.speed, list(bounds))
        except DamperCasadiError as e:
            for rows in per_point:
                rows.append(failed(e))
            continue
        if held:   # a mistake of the question, not of this candidate: refused before any screening
            raise SearchError(f"--at {', '.join(held)}: network {cand.label} fits it in the screen; screen at "
                              "values of the set's fixed parameters (the static spring k, the masses)")
        for point, rows in zip(points, per_point):
            try:
                sc.set_values({k: v for k, v in point.items() if k in sc.model.dynamics.param_names})
                r = screen_candidate(sc, bounds, spec.starts)
                at = {**model.values, **point}
                row = {**base, **r, "units": {k: model.unit(k) for k in bounds},
                       "modes": _modes_at(model, r["params"], at) if math.isfinite(r["value"]) else []}
            except DamperCasadiError as e:
                row = failed(e)
            if point:
                row["at"] = dict(point)
            rows.append(row)
            if progress:
                where = ", ".join(f"{k}={_fmt(v)} {model.unit(k)}" for k, v in point.items())
                progress(f"screen {cand.label:<28} {MEASURES[spec.measure][0]} = {row['value']:.6g} "
                         f"{MEASURES[spec.measure][1]} ({row['status']}){' at ' + where if where else ''}")
    out = []
    for rows in per_point:
        conv = next(r for r in rows if r["conventional"])
        for r in rows:
            r["gain_pct"] = 100 * (1 - r["value"] / conv["value"]) if math.isfinite(r["value"]) and \
                math.isfinite(conv["value"]) else float("nan")
        order = sorted(rows, key=lambda r: (not math.isfinite(r["value"]), r["value"]))
        for i, r in enumerate(order, 1):
            r["screen_rank"] = i
        out.append(order)
    return out


def _modes_at(model, params: dict, values: dict | None = None) -> list[dict]:
    """The undamped modes (name, Hz) of ``model`` with ``params`` (its equations as derived),
    at ``values`` (default: the model's)."""
    from damper_casadi.analysis.linear import linearise
    from damper_casadi.analysis.modes import modal_analysis

    try:
        lm = linearise(model, {**(model.values if values is None else values), **params})
        res = modal_analysis(lm.M, lm.K, model.topology.coordinates)
    except DamperCasadiError:
        return []
    return [{"label": m.label, "f_hz": float(m.freq_hz)} for m in res.modes]


def _model_options(spec: SearchSpec) -> dict:
    from damper_casadi.catalog import resolve_model

    return resolve_model(spec.model).options()


# --- the lap fit of the short list ---------------------------------------------------------


@dataclass(frozen=True)
class LapTask:
    """One short-list fit (picklable: the worker reads the search and problem files again)."""

    key: str
    search: str
    overrides: tuple
    networks: str
    label: str
    screen_params: tuple
    quick: bool
    lap_file: str | None
    starts: int


def lap_problem(spec: SearchSpec, cand: Candidate, screen_params: dict, quick: bool, lap_file=None):
    """The lap problem of ``cand``: the short list's problem file with the candidate's car."""
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    ps = load_problem_spec(spec.problem)
    damper, extra = _lap_options(ps)
    model, _ = candidate_model(spec, cand, damper=damper, extra_options=extra)
    terms = getattr(ps.objective, "terms", None) or ()
    static = any(getattr(t, "static_reference", False) for t in terms)
    vals = dict(model.values)
    used = set(vals)
    free = {}
    start = {}
    for name in used:
        kind = model.kind(name)
        if name in ps.free:
            lo, hi, ini = ps.free[name]
            if kind in spec.bounds and not cand.conventional:
                # a strut's damper: within the search's bounds as well (a damper behind a light
                # node is a fast mode the problem's step resolves only up to some damping)
                lo, hi = max(lo, spec.bounds[kind][0]), min(hi, spec.bounds[kind][1])
            free[name] = (lo, hi, ini)
        elif kind in ("damping", "inertance") or (kind == "stiffness" and _is_strut_spring(name) and not static):
            lo, hi = spec.bounds[kind]
            free[name] = (lo, hi, None)
    fixed = {k: v for k, v in ps.fixed.items() if k in used and k not in free}
    # anti-roll bars keep the screen's stiffness, and so do a strut's springs under a term
    # measured from the static equilibrium (grip, road holding, travel refuse them free: they
    # move it)
    held = {k: float(v) for k, v in screen_params.items() if k in used and k not in free and
            (model.kind(k) == "torsional_stiffness" or (model.kind(k) == "stiffness" and _is_strut_spring(k)))}
    fixed.update(held)
    for name in used:  # a second damper's or a heave element's knee velocity: the axle damper's
        if model.kind(name) == "velocity" and name not in fixed and name not in free and _sibling(name, fixed):
            fixed[name] = fixed[_sibling(name, fixed)]
    for name, (lo, hi, _) in free.items():
        v = _screen_value(name, screen_params)
        if v is not None:
            start[name] = min(max(v, lo), hi)
    spec2 = dataclasses.replace(ps, free=free, fixed=fixed, name=f"{ps.name}_search")
    prob = build_problem(spec2, lap_file=lap_file, quick=quick, warm=start, model=model)
    prob.origin["held_at_screen"] = held
    return prob


def _lap_options(ps) -> tuple[str, dict]:
    """The lap problem's damper law and its other model options (the search sets the struts,
    and with them the inerters)."""
    return ps.options.get("damper", "linear"), {k: v for k, v in ps.options.items() if k not in ("damper", "inerters")}


def _screen_value(name: str, screen: dict):
    """The screen's value for a lap parameter: itself, or a knee law's slope from the linear ``c``."""
    import re

    if name in screen:
        return screen[name]
    m = re.fullmatch(r"c[12](.*?)(_bump|_reb)?", name) or re.fullmatch(r"c(.*?)_[0-9]", name)
    if m:
        return screen.get(f"c{m.group(1)}")
    return None


def solve_lap_task(task: LapTask) -> dict:
    from damper_casadi.studies.batch import _timed_row

    def work():
        spec = load_search(task.search, networks=task.networks, sets=dict(task.overrides))
        cand = next(c for c in spec.candidates() if c.label == task.label)
        prob = lap_problem(spec, cand, dict(task.screen_params), task.quick, task.lap_file)
        res = prob.solve()
        best = res
        multi = {}
        if task.starts:
            from damper_casadi.studies.multistart import multistart_problem

            ms = multistart_problem(prob, task.starts)
            b = ms.best
            multi = {"starts": len(ms.starts), "optima": len(ms.optima), "initial_reaches_best": ms.initial_reaches_best}
            if b is not None and b.get("success") and (not res.success or
                                                      res.objective_sense * (b["objective"] - res.objective) < 0):
                prob2 = dataclasses.replace(prob.checked(), free=tuple(dataclasses.replace(f, initial=b["params"][f.name])
                                                             for f in prob.free))
                best = prob2.solve()
        return {"success": bool(best.success), "status": best.status, "objective": float(best.objective),
                "objective_label": best.objective_output, "objective_unit": best.objective_unit,
                "objective_sense": int(best.objective_sense),
                "params": {k: float(v) for k, v in best.params.items()},
                "units": {k: prob.model.unit(k) for k in best.params},
                "bounds": {f.name: [f.lower, f.upper] for f in prob.free},
                "held": dict(prob.origin.get("held_at_screen", {})),
                "at_bound": dict(best.on_bounds),
                "iterations": int(best.iterations), "multistart": multi, "error": ""}

    return _timed_row(task.key, {"network": task.label}, work)


def run_search(spec: SearchSpec, out_dir=None, backend: str = "processes", workers: int | None = None,
               dask_address: str | None = None, quick: bool = False, lap_file=None, resume: bool = False,
               progress=None, search_ref=None) -> dict:
    """The screen, then the short list's lap fits; the ranked report (see :func:`write_outputs`)."""
    from damper_casadi.studies import journal
    from damper_casadi.studies.batch import run_tasks

    say = progress or (lambda s: None)
    screen = run_screen(spec, say)
    report = {"search": spec.name, "description": spec.description, "model": spec.model, "params": spec.params,
              "measure": spec.measure, "measure_label": MEASURES[spec.measure][0],
              "measure_unit": MEASURES[spec.measure][1], "road_class": spec.road_class, "speed_m_s": spec.speed,
              "node_mass_kg": spec.node_mass, "screen": screen, "lap": None}
    if spec.screen_only:
        return report
    finite = [r for r in screen if math.isfinite(r["value"]) and not r["conventional"]]
    short = [next(r for r in screen if r["conventional"])] + finite[: spec.short_list]
    key_hash = spec.definition_hash() + ("-quick" if quick else "") + (f"-{lap_file}" if lap_file else "")
    tasks = [LapTask(key=f"{key_hash}:{r['network']}", search=str(search_ref or spec.path),
                     overrides=tuple(sorted(spec.overrides.items())), networks=",".join(n.text for n in spec.networks),
                     label=r["network"], screen_params=tuple(sorted(r["params"].items())), quick=quick,
                     lap_file=str(lap_file) if lap_file else None, starts=spec.lap_starts) for r in short]
    done = {}
    jpath = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        jpath = out / f"{spec.name}_search.jsonl"
        if resume:
            journal.repair(jpath)
            done = {k: v for k, v in journal.read_rows(jpath).items() if v.get("success")}
        elif jpath.exists():
            jpath.unlink()
    todo = [t for t in tasks if t.key not in done]
    if len(tasks) > len(todo):
        say(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} lap fits from {jpath}")
    say(f"lap fits of the short list ({len(todo)}): {', '.join(t.label for t in todo)}")

    def on_row(row):
        if jpath is not None:
            journal.append(jpath, row)
        obj = row.get("objective")
        say(f"lap   {row['network']:<28} {row.get('objective_label') or ''} = {obj:.6g} {row.get('objective_unit') or ''} "
            f"({row['status']}, {row.get('wall_s', float('nan')):.1f} s)")

    rows = run_tasks(todo, backend=backend, workers=workers, dask_address=dask_address, on_row=on_row,
                     fn=solve_lap_task) if todo else []
    by_key = {**done, **{r["key"]: r for r in rows}}
    lap_rows = [by_key[t.key] for t in tasks]
    base = lap_rows[0]
    sense = base.get("objective_sense", 1) or 1
    for r in lap_rows:
        ok = r.get("success") and base.get("success")
        r["gain_pct"] = (100 * sense * (base["objective"] - r["objective"]) / abs(base["objective"])
                         if ok else float("nan"))
        r.setdefault("at_bound", {})  # the result's own on_bounds (within 0.1 % of a bound)
    ranked = sorted(lap_rows, key=lambda r: (not r.get("success"),
                                             sense * r["objective"] if r.get("success") else 0.0))
    for i, r in enumerate(ranked, 1):
        r["rank"] = i
    report["lap"] = {"problem": spec.problem, "quick": quick, "rows": ranked,
                     "objective_label": base.get("objective_label"), "objective_unit": base.get("objective_unit")}
    return report


# --- ranked and explained ------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _linear_options(spec: SearchSpec) -> dict | None:
    return {"tyre_liftoff": False} if "tyre_liftoff" in _model_options(spec) else None


def format_report(report: dict) -> str:
    unit = report["measure_unit"]
    lines = [f"search {report['search']}: {report['measure_label']} [{unit}] on ISO 8608 class "
             f"{report['road_class']} at {report['speed_m_s']:g} m/s (linear screen; strut nodes "
             f"{report['node_mass_kg']:g} kg)",
             f"  {'rank':>4}  {'network':<28} {'value':>11} {'gain %':>8}  {'status':<14} values"]
    for r in report["screen"]:
        vals = ", ".join(f"{k}={_fmt(v)} {r['units'].get(k, '')}".strip() + (f" (at {r['at_bound'][k]} bound)"
                         if k in r.get("at_bound", {}) else "") for k, v in r["params"].items())
        lines.append(f"  {r['screen_rank']:>4}  {r['network']:<28} {r['value']:>11.5g} {r['gain_pct']:>8.2f}  "
                     f"{r['status'][:14]:<14} {vals}")
        if r.get("modes") and (r["screen_rank"] <= 3 or r["conventional"]):
            lines.append(f"  {'':>4}  {'':<28} modes: " + ", ".join(f"{m['label']} {m['f_hz']:.3g} Hz"
                                                                   for m in r["modes"]))
    lap = report.get("lap")
    if lap:
        lines.append(f"lap fits ({'quick lap of ' if lap['quick'] else ''}problem {Path(str(lap['problem'])).stem}): "
                     f"{lap['objective_label']} [{lap['objective_unit']}]")
        lines.append(f"  {'rank':>4}  {'network':<28} {'value':>11} {'gain %':>8}  {'status':<26} values")
        for r in lap["rows"]:
            vals = ", ".join(f"{k}={_fmt(v)} {r.get('units', {}).get(k, '')}".strip() +
                             (f" (at {r['at_bound'][k]} bound)" if k in r.get("at_bound", {}) else "")
                             for k, v in r.get("params", {}).items())
            held = ", ".join(f"{k}={_fmt(v)}" for k, v in r.get("held", {}).items())
            if held:
                vals += f"; held at the screen's {held}"
            lines.append(f"  {r['rank']:>4}  {r['network']:<28} {r['objective']:>11.5g} {r['gain_pct']:>8.2f}  "
                         f"{r['status']:<26} {vals or r.get('error', '')}")
    if report.get("winner"):
        w = report["winner"]
        lines.append(f"winner: {w['network']} ({w['stage']}); its model file {w['model_file']} and values "
                     f"{w['params_file']}")
    return "\n".join(lines)


def winner_of(report: dict) -> tuple[dict, str] | None:
    lap = report.get("lap")
    if lap and any(r.get("success") for r in lap["rows"]):
        return next(r for r in lap["rows"] if r.get("success")), "lap fit"
    ok = [r for r in report["screen"] if math.isfinite(r["value"])]
    return (ok[0], "linear screen") if ok else None


def write_winner(spec: SearchSpec, report: dict, folder: Path) -> dict | None:
    """The winner as a model file and a parameter file (``modes``, ``solve`` and ``export-c``
    take them as any user model)."""
    from damper_casadi.catalog import resolve_model

    got = winner_of(report)
    if got is None:
        return None
    row, stage = got
    cands = {c.label: c for c in spec.candidates()}
    cand = cands[row["network"]]
    src = resolve_model(spec.model)
    damper, extra = "linear", _linear_options(spec) or {}
    if stage == "lap fit":
        from damper_casadi.fit.problem_file import load_problem_spec

        damper, extra = _lap_options(load_problem_spec(spec.problem))
    model, opts = candidate_model(spec, cand, damper=damper, extra_options=extra,
                                  start={**row.get("held", {}), **row["params"]})
    name = f"{spec.name}_winner"
    base_specs = dict(src.parameters)
    new_specs = {k: v for k, v in model.specs.items() if k not in base_specs}
    ref = repr(src.ref) if src.bundled else repr(str(src.path))
    folder.mkdir(parents=True, exist_ok=True)
    py = folder / f"{name}.py"
    toml = folder / f"{name}.toml"
    spec_lines = "".join(f"    {k!r}: ParamSpec({k!r}, {v.kind!r}, {v.description!r}, {v.bound!r}),\n"
                         for k, v in new_specs.items())
    text = f'''"""The winner of topology search '{spec.name}' ({stage}): {row["network"]}.

Written by ``damper-casadi search``: the base model {src.ref} with the options below. Load it
with its parameter file: ``damper-casadi modes {py.name} --params {toml.name}``.
"""

import dataclasses

from damper_casadi.catalog import resolve_model
from damper_casadi.params import ParamSpec

NAME = {name!r}
DESCRIPTION = {f"{src.name} with {row['network']} (search {spec.name})"!r}
OPTIONS = {opts!r}
_BASE = resolve_model({ref})
PARAMETERS = {{
    **_BASE.parameters,
{spec_lines}}}


def build():
    return dataclasses.replace(_BASE.make_topology(**OPTIONS), name=NAME)
'''
    values = dict(model.values)
    lines = [f"# Values of the winner of search '{spec.name}' ({stage}), SI.", "[set]", f"name = {name!r}",
             'convention = "si"', f"description = {('winner of search ' + spec.name)!r}", "", f"[{name}]"]
    for k in sorted(values):
        unit = model.unit(k)
        lines.append(f"{k} = \"{values[k]!r} {unit}\"" if unit not in ("", "1") else f"{k} = {values[k]!r}")
    write_atomic(py, text)
    write_atomic(toml, "\n".join(lines) + "\n")
    return {"network": row["network"], "stage": stage, "model_file": str(py), "params_file": str(toml)}


def write_outputs(spec: SearchSpec, report: dict, out_dir) -> list[str]:
    """``<name>_search.json``, ``_screen.csv``, ``_lap.csv``, ``_gains.png``,
    ``_response.png`` and the winner's files in ``winner/``."""
    import csv
    import io

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    w = write_winner(spec, report, out / "winner")
    report["winner"] = w

    def table(name, rows, label, rank, value):
        """A ranked table as CSV: rank, network, value, gain, status, every value with its unit."""
        buf = io.StringIO()
        names = sorted({k for r in rows for k in r.get("params", {})})
        wr = csv.writer(buf)
        wr.writerow(["rank", "network", label, "gain_pct", "status",
                     *[f"{n} [{next((r['units'][n] for r in rows if n in r.get('units', {})), '')}]" for n in names]])
        for r in rows:
            wr.writerow([r[rank], r["network"], r[value], r["gain_pct"], r["status"],
                         *[r.get("params", {}).get(n, "") for n in names]])
        write_atomic(out / name, buf.getvalue())
        files.append(name)

    table(f"{spec.name}_screen.csv", report["screen"], f"{spec.measure} [{MEASURES[spec.measure][1]}]",
          "screen_rank", "value")
    if report.get("lap"):
        lap = report["lap"]
        table(f"{spec.name}_lap.csv", lap["rows"], f"{lap['objective_label']} [{lap['objective_unit']}]", "rank",
              "objective")
    plot_gains(report, out / f"{spec.name}_gains.png")
    files.append(f"{spec.name}_gains.png")
    try:
        plot_responses(spec, report, out / f"{spec.name}_response.png")
        files.append(f"{spec.name}_response.png")
    except DamperCasadiError as e:  # a model without the response outputs: say so, keep the rest
        report["response_plot_error"] = str(e)
    if w:
        files += [str(Path("winner") / Path(w["model_file"]).name), str(Path("winner") / Path(w["params_file"]).name)]
    report["files"] = files
    write_atomic(out / f"{spec.name}_search.json", json.dumps(finite_json(report), indent=2, default=str))
    files.insert(0, f"{spec.name}_search.json")
    return files


def plot_gains(report: dict, path: Path) -> None:
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()
    panels = [("linear screen: " + report["measure_label"], report["screen"], "gain_pct")]
    if report.get("lap"):
        panels.append((f"lap fit: {report['lap']['objective_label']}", report["lap"]["rows"], "gain_pct"))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 0.35 * len(report["screen"]) + 1.8),
                             squeeze=False)
    for ax, (title, rows, key) in zip(axes[0], panels):
        rows = [r for r in rows if r.get(key) is not None and math.isfinite(r.get(key, float("nan")))]
        labels = [r["network"] for r in rows][::-1]
        gains = [r[key] for r in rows][::-1]
        ax.barh(labels, gains, color=["tab:green" if g > 0 else "tab:red" for g in gains])
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlabel("gain over the conventional strut [%]")
        ax.set_title(title, fontsize=10)
    fig.suptitle(f"search {report['search']}", fontsize=11)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_responses(spec: SearchSpec, report: dict, path: Path, few: int = 3) -> None:
    """|H(f)| of the screen's measure (per unit road height at the first road input) for the
    conventional strut and the best ``few`` candidates at their screen optima."""
    from damper_casadi.analysis.random_road import frequency_response
    from damper_casadi.plotting import _plt, save_figure

    plt = _plt()

    cands = {c.label: c for c in spec.candidates()}
    rows = [r for r in report["screen"] if r["conventional"]] + \
        [r for r in report["screen"] if not r["conventional"] and math.isfinite(r["value"])][:few]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    f = np.logspace(-1, 2, 300)
    for r in rows:
        model, _ = candidate_model(spec, cands[r["network"]], start=r["params"], extra_options=_linear_options(spec))
        fr = frequency_response(model, freq_hz=f)
        acc = [i for i, n in enumerate(fr.output_names) if n.endswith("acceleration")]
        tyre = [i for i, n in enumerate(fr.output_names) if n.endswith("dynamic_load")]
        style = dict(lw=2.2, color="k") if r["conventional"] else dict(lw=1.4)
        for ax, idx in zip(axes, (acc, tyre)):
            if idx:
                ax.loglog(f, np.abs(fr.H[:, idx[0], 0]), label=r["network"], **style)
    axes[0].set_title("body acceleration per road height [(m/s^2)/m]", fontsize=10)
    axes[1].set_title("dynamic tyre load per road height [N/m]", fontsize=10)
    for ax in axes:
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"search {report['search']}: the best networks at their screen optima against the conventional "
                 "strut", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


# --- the screen at several values of a fixed parameter ---------------------------------------


def parse_points(spec: SearchSpec, items) -> list[dict]:
    """``["k=10 kN/m", "k=40 kN/m", ...]`` (the command line's ``--at``) as points
    ``[{"k": 10000.0}, ...]`` in SI; each item is one point. A name that is not a parameter of
    the search's model, or a value of the wrong kind, is an error naming it."""
    from damper_casadi.catalog import resolve_model
    from damper_casadi.fit.problem_file import split_assignment

    specs = dict(resolve_model(spec.model).parameters)
    points = []
    for item in items or ():
        name, raw = split_assignment(item, "--at", 'k="40 kN/m"', SearchError)
        points.append({name: _option_value("--at", name, raw, specs, spec.model)})
    return points


def screen_at_report(spec: SearchSpec, points: list[dict], rows_at: list[list[dict]]) -> dict:
    """One row per network with its value, gain and status at each point (the order of the
    first point's ranking), for tables, CSV and the plot."""
    order = [r["network"] for r in rows_at[0]]
    table = []
    for net in order:
        cells = [next(r for r in rows if r["network"] == net) for rows in rows_at]
        table.append({"network": net, "conventional": cells[0]["conventional"],
                      "at": [{"value": c["value"], "gain_pct": c["gain_pct"], "status": c["status"],
                              "params": c["params"], "rank": c["screen_rank"]} for c in cells]})
    return {"search": spec.name, "measure": spec.measure, "measure_label": MEASURES[spec.measure][0],
            "measure_unit": MEASURES[spec.measure][1], "road_class": spec.road_class, "speed_m_s": spec.speed,
            "points": points, "networks": table}


def _point_label(point: dict, units: dict) -> str:
    """``k = 40 kN/m``: forces, stiffnesses and dampings of a thousand or more in kilo-units."""
    def one(v: float, unit: str) -> str:
        if unit.startswith("N") and abs(v) >= 1e3:
            return f"{v / 1e3:.4g} k{unit}"
        return f"{v:.4g} {unit}".strip()

    return ", ".join(f"{k} = {one(v, units.get(k, ''))}" for k, v in point.items())


def format_screen_at(report: dict, units: dict) -> str:
    pts = [_point_label(p, units) for p in report["points"]]
    width = max(16, *(len(p) for p in pts))
    lines = [f"search {report['search']}: {report['measure_label']} [{report['measure_unit']}] on ISO 8608 class "
             f"{report['road_class']} at {report['speed_m_s']:g} m/s, linear screen at each point (gain over the "
             "conventional strut)",
             f"  {'network':<24} " + " ".join(f"{p:>{width}}" for p in pts)]
    for row in report["networks"]:
        cells = []
        for c in row["at"]:
            txt = f"{c['value']:.4f} ({c['gain_pct']:+.1f} %)" if math.isfinite(c["value"]) else "unstable"
            cells.append(f"{txt + ('' if c['status'] == 'optimal' else ' *'):>{width}}")
        lines.append(f"  {row['network']:<24} " + " ".join(cells))
    if any(c["status"] != "optimal" for row in report["networks"] for c in row["at"]):
        lines.append("  (* not optimal: see the JSON's status)")
    return "\n".join(lines)


def write_screen_at(spec: SearchSpec, report: dict, units: dict, out_dir) -> list[str]:
    """``<name>_screen_at.csv`` (a row per network and point: value, gain, status, the
    candidate's values) and ``<name>_screen_at.png`` (gain against the point's value)."""
    import csv
    import io

    from damper_casadi.plotting import _plt, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = sorted({k for p in report["points"] for k in p})
    params = sorted({k for row in report["networks"] for c in row["at"] for k in c["params"]})
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(["network", *[f"{n} [{units.get(n, '')}]" for n in names],
                 f"{spec.measure} [{MEASURES[spec.measure][1]}]", "gain_pct", "rank", "status",
                 *[f"{n} [{units.get(n, '')}]" for n in params]])
    for row in report["networks"]:
        for p, c in zip(report["points"], row["at"]):
            wr.writerow([row["network"], *[p.get(n, "") for n in names], c["value"], c["gain_pct"], c["rank"],
                         c["status"], *[c["params"].get(n, "") for n in params]])
    csv_name = f"{spec.name}_screen_at.csv"
    write_atomic(out / csv_name, buf.getvalue())
    files = [csv_name]
    if len(names) == 1:
        plt = _plt()
        fig, ax = plt.subplots(figsize=(7.5, 4.5))
        xs = [p[names[0]] for p in report["points"]]
        for row in report["networks"]:
            if row["conventional"]:
                continue
            ys = [c["gain_pct"] if math.isfinite(c["gain_pct"]) else float("nan") for c in row["at"]]
            ax.plot(xs, ys, "o-", label=row["network"])
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(f"{names[0]} [{units.get(names[0], '')}]")
        ax.set_ylabel(f"gain over the conventional strut [%]\n({report['measure_label']})")
        ax.set_title(f"{spec.name}: linear screen at each {names[0]}")
        ax.legend(fontsize=8, ncol=2)
        ax.grid(alpha=0.3)
        png = f"{spec.name}_screen_at.png"
        save_figure(fig, out / png)
        plt.close(fig)
        files.append(png)
    return files
