"""Topology search, its file: the search file read and checked into a :class:`SearchSpec`
(candidates, bounds, the screen's and the lap stage's settings); see
:mod:`damper_casadi.studies.topology_search`."""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from damper_casadi.errors import DamperCasadiError
from damper_casadi.symbolic.networks import NetworkError, enumerate_networks, parse
from damper_casadi.textfile import check_keys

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
#: each bound kind's SI unit, as the report states the search's box
BOUND_UNITS = {"damping": "N*s/m", "inertance": "kg", "stiffness": "N/m", "torsional_stiffness": "N*m/rad"}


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
    weighting: str | None = None  # the comfort measure's ISO 2631-1 weighting ("wk", "wd")
    bounds_given: tuple = ()  # the kinds the file's [bounds] gives (the others: DEFAULT_BOUNDS)
    lap_node_mass: float | None = None  # [lap] node_mass [kg]: the lap fits' (default: node_mass)

    @property
    def lap_node(self) -> float:
        """The strut nodes' mass [kg] in the lap fits (which integrate the nodes in time)."""
        return self.node_mass if self.lap_node_mass is None else self.lap_node_mass

    @property
    def measure_label(self) -> str:
        """The measure as reported, its frequency weighting named."""
        label = MEASURES[self.measure][0]
        return f"{label}, ISO 2631-1 {self.weighting.capitalize()}-weighted" if self.weighting else label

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
                screen_only: bool = False, node_mass: str | None = None, budget: str | None = None) -> SearchSpec:
    """Read and check a search file (a bundled search's name or a path); ``networks``
    (comma-separated), ``measure``, ``sets`` (``--set`` NAME=VALUE strings) and ``node_mass``
    (a mass with its unit, ``"0 kg"``: ideal nodes) override it; ``budget`` (``"2,2,2"``: at
    most that many dampers, inerters and extra springs) replaces the file's [networks]."""
    path = search_path(ref)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SearchError(f"{path}: not valid TOML: {e}") from None
    check_keys(data, sorted({"search", "networks", "bounds", "screen", "lap", "fixed"}), f"{path}", SearchError,
               "table(s)")
    s, src, opts, params = _search_table(path, data)
    if node_mass is not None:
        s = {**s, "node_mass": node_mass}
    places, node_mass = _places(path, s, src)
    if budget is not None:
        if networks is not None:
            raise SearchError("--budget and --networks both give the networks; give one")
        try:
            nb = [int(x) for x in str(budget).split(",")]
            if len(nb) != 3:
                raise ValueError
        except ValueError:
            raise SearchError(f"--budget {budget!r}: three whole numbers DAMPERS,INERTERS,SPRINGS, e.g. 2,2,2") from None
        data = {**data, "networks": dict(zip(("dampers", "inerters", "springs"), nb))}
    uniq = _networks_table(path, data, networks)
    sc, lap = data.get("screen", {}), data.get("lap", {})
    for tname, t in (("screen", sc), ("lap", lap), ("bounds", data.get("bounds", {}))):
        if not isinstance(t, dict):
            raise SearchError(f"{path}: [{tname}] must be a table")
    meas, speed, starts, road_class, weighting = _screen_table(path, sc, measure)
    problem, short, lap_starts, lap_node_mass = _lap_table(path, lap, screen_only)
    if problem is not None and (node_mass if lap_node_mass is None else lap_node_mass) == 0 and \
            any(n.n_nodes for n in uniq):
        raise SearchError(f"{path}: [search] node_mass = 0 kg makes the strut nodes ideal, which the screen reduces "
                          "exactly, but a lap fit integrates the nodes in time and needs them to have a mass: give "
                          "[lap] node_mass (e.g. \"0.5 kg\"), or screen only (--screen-only)")
    fixed = _fixed_table(path, data, src, sets)
    return SearchSpec(path=path, name=s["name"], description=str(s.get("description", "")), model=src.ref,
                      params=params, options=dict(opts), fixed=fixed,
                      places=tuple(places), networks=tuple(uniq), bounds=_bounds(path, data.get("bounds", {})),
                      node_mass=node_mass, measure=meas, road_class=road_class, speed=speed, starts=starts,
                      problem=problem, short_list=short, lap_starts=lap_starts, overrides=dict(sets or {}),
                      weighting=weighting, bounds_given=tuple(data.get("bounds", {})), lap_node_mass=lap_node_mass)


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
    if not node_mass >= 0:
        raise SearchError(f"{path}: [search] node_mass = {s.get('node_mass')!r}: a mass >= 0 kg (0: ideal nodes)")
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
    """[screen]: ``(measure, speed [m/s], starts, road class, weighting)``; ``weighting``
    (``"wk"``, ``"wd"``, ``"none"``) is the comfort measure's ISO 2631-1 frequency weighting."""
    from damper_casadi.inputs.roads import class_gd_n0

    _only(path, "screen", sc, {"measure", "class", "speed", "starts", "weighting"})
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
    from damper_casadi.analysis.iso2631 import check_weighting

    try:
        weighting = check_weighting(sc.get("weighting", "none"), f"{path}: [screen] weighting")
    except DamperCasadiError as e:
        raise SearchError(str(e)) from None
    if weighting is not None and meas != "comfort":
        raise SearchError(f"{path}: [screen] weighting = {sc['weighting']!r} weights the comfort measure's "
                          f"acceleration; the measure here is {meas!r}")
    return meas, speed, starts, road_class, weighting


def _lap_table(path: Path, lap: dict, screen_only: bool):
    """[lap]: ``(problem or None, short_list, starts, node_mass or None)``: the lap problem the
    short list is fitted on, and the strut nodes' mass [kg] in its fits."""
    from damper_casadi.fit.problem_file import problem_names

    _only(path, "lap", lap, {"problem", "short_list", "starts", "node_mass"})
    lap_node_mass = None
    if "node_mass" in lap:
        lap_node_mass = _quantity(path, "lap", "node_mass", lap["node_mass"], "mass")
        if not lap_node_mass > 0:
            raise SearchError(f"{path}: [lap] node_mass = {lap['node_mass']!r}: a lap fit's nodes need a mass > 0 kg")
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
    return problem, short, lap_starts, lap_node_mass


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
