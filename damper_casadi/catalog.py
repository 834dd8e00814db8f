"""Models and parameter sets, found by name (bundled) or by path (your own); the
:class:`Model` bundle.

A *model reference* is a bundled model's name (``"full_car_7dof"``) or the path of a
Python file that defines what a bundled model module defines:

``NAME``
    the model's name (a Python identifier: it names the model's table in parameter files
    and the generated C functions);
``PARAMETERS``
    a dict ``name -> ParamSpec`` (kind, description, sign) of every parameter;
``build(**options) -> Topology``
    the factory; its keyword arguments' defaults are the model's options;
``required_parameters(**options)`` (optional)
    the parameters a parameter set must give (default: every parameter the topology
    uses);
``DESCRIPTION`` (optional)
    one line.

**Loading a model file executes it**, like importing any Python module: load only files
you trust. :func:`resolve_model` is the one door: the CLI, problem files, sweeps and
:func:`damper_casadi.codegen.export.export_c` all go through it.

``Model.load("full_car_7dof", params="unm_fsae_2007", damper="knee")`` builds the
topology, loads and checks the parameters it needs, and derives, emits and linearises
on demand; ``Model.from_topology(topology, values)`` does the same for a topology built
in Python.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.util
import inspect
import keyword
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Callable, Mapping

from damper_casadi.errors import DamperCasadiError, ParameterError, UnknownNameError
from damper_casadi.params import KINDS, ParameterSet, ParamSpec, load_parameter_file

DEFAULT_PARAMS = "unm_fsae_2007"


class ModelFileError(UnknownNameError):
    """A model file cannot be loaded or does not define a model."""


#: the longest model or problem name: names make file names (``libdamper_<model>.so``,
#: ``<problem>_trajectory.csv``), which most file systems cap at 255 bytes
MAX_NAME = 64


def _models_package() -> ModuleType:
    return importlib.import_module("damper_casadi.models")


def model_names() -> tuple[str, ...]:
    """Names of the bundled models, in thesis order."""
    return tuple(_models_package().MODEL_MODULES)


def model_module(name: str) -> ModuleType:
    """The factory module of a bundled model."""
    if name not in model_names():
        raise UnknownNameError(f"unknown model '{name}'; bundled models: {', '.join(model_names())} "
                               f"(or give a path to a model .py file)")
    return importlib.import_module(f"damper_casadi.models.{name}")


@dataclass(frozen=True)
class ModelSource:
    """Where a model comes from: a bundled module or a user's model file.

    Attributes
    ----------
    name : str
        ``NAME``.
    ref : str
        What rebuilds it anywhere: the bundled name, or the model file's absolute path.
    path : Path or None
        The model file (None for bundled models).
    parameters : dict of str to ParamSpec
    build : callable
    description : str
    required_parameters : callable or None
    """

    name: str
    ref: str
    path: Path | None
    parameters: Mapping[str, ParamSpec]
    build: Callable
    description: str = ""
    required_parameters: Callable | None = None
    module: ModuleType | None = field(default=None, compare=False, repr=False)

    @property
    def bundled(self) -> bool:
        return self.path is None

    @property
    def where(self) -> str:
        """'model file '/x/my_car.py'' or 'model 'full_car_7dof'' for messages."""
        return f"model file '{self.path}'" if self.path else f"model '{self.name}'"

    def options(self) -> dict[str, object]:
        """The keyword options of ``build`` with their defaults."""
        sig = inspect.signature(self.build)
        return {k: v.default for k, v in sig.parameters.items()
                if v.kind in (v.POSITIONAL_OR_KEYWORD, v.KEYWORD_ONLY) and v.default is not v.empty}

    def check_options(self, options: Mapping) -> None:
        allowed = self.options()
        bad = sorted(set(options) - set(allowed))
        if bad:
            raise DamperCasadiError(
                f"{self.where} has no option(s) {', '.join(bad)}; options: "
                + (", ".join(f"{k}={v!r}" for k, v in allowed.items()) or "none")
            )
        for k, v in options.items():
            default = allowed[k]
            if isinstance(default, bool) and not isinstance(v, bool):
                raise DamperCasadiError(f"{self.where}: option {k}={v!r} must be true or false")

    def make_topology(self, **options):
        """``build(**options)``, checked: a model file's exceptions become one clear error."""
        from damper_casadi.symbolic import Topology

        self.check_options(options)
        if self.bundled:
            top = self.build(**options)
        else:
            try:
                with contextlib.redirect_stdout(sys.stderr):  # a print() must not break --json
                    top = self.build(**options)
            except SystemExit as e:
                raise ModelFileError(f"{self.where}: build({_call(options)}) called sys.exit({e.code!r})") from None
            except DamperCasadiError as e:
                raise ModelFileError(f"{self.where}: build({_call(options)}) failed: {e}") from None
            except Exception as e:  # a user's code: report what it raised, in one line
                raise ModelFileError(
                    f"{self.where}: build({_call(options)}) raised {type(e).__name__}: {_one_line(e)}"
                ) from None
        if not isinstance(top, Topology):
            raise ModelFileError(
                f"{self.where}: build({_call(options)}) returned {type(top).__name__}, not a "
                f"damper_casadi.symbolic.Topology"
            )
        # a parameter named like a coordinate or an input would be that coordinate (one SymPy
        # symbol): its value would silently never be used
        taken = {c.name: "coordinate" for c in top.coordinates}
        taken.update({i.name: "input" for i in top.inputs})
        clash = [f"{k} (a {taken[k]})" for k in self.parameters if k in taken]
        if clash:
            raise ModelFileError(f"{self.where}: PARAMETERS names {', '.join(clash)} of the topology; a parameter "
                                 f"needs a name of its own")
        if not self.bundled:  # a model file declares what it uses (a parameter file is checked against it)
            undeclared = sorted(s.name for s in top.parameter_symbols if s.name not in self.parameters)
            if undeclared:
                raise ModelFileError(f"{self.where}: build({_call(options)}) uses parameter(s) "
                                     f"{', '.join(undeclared)}, which PARAMETERS does not declare; add a ParamSpec "
                                     f"for each (its kind and description)")
        return top

    def required(self, topology, **options) -> list[str]:
        """The parameters a set must give for ``options``."""
        if self.required_parameters is None:
            return [s.name for s in topology.parameter_symbols]
        fn = self.required_parameters
        sig = inspect.signature(fn).parameters
        try:
            names = list(fn(**{k: v for k, v in options.items() if k in sig}))
        except DamperCasadiError:
            raise
        except Exception as e:
            raise ModelFileError(f"{self.where}: required_parameters() raised {type(e).__name__}: {_one_line(e)}") \
                from None
        bad = [n for n in names if not isinstance(n, str)]
        if bad:
            raise ModelFileError(f"{self.where}: required_parameters() returned {bad[0]!r}, not a parameter name")
        # (a model file's topology uses only declared parameters: make_topology checks it)
        unknown = [] if self.bundled else [n for n in names if n not in self.parameters]
        if unknown:
            raise ModelFileError(f"{self.where}: required_parameters() names {', '.join(unknown)}, which neither "
                                 f"PARAMETERS nor the topology has; PARAMETERS: {', '.join(self.parameters)}")
        return names


def _call(options: Mapping) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in options.items())


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or "(no message)"


def is_model_file(ref: str | Path) -> bool:
    """Whether ``ref`` names a file rather than a bundled model."""
    s = str(ref)
    return s.endswith(".py") or "/" in s or "\\" in s


def resolve_model(ref, relative_to: Path | None = None) -> ModelSource:
    """The model a reference names: a bundled name, or a path to a model file.

    Parameters
    ----------
    ref : str, Path, ModelSource or Model
        A bundled model name (``damper-casadi models`` lists them), or the path of a model
        file (a Python file with ``NAME`` and ``build()``). A :class:`ModelSource` or a
        :class:`Model` passes through (as its source).
    relative_to : Path, optional
        The folder a relative path is read from (e.g. that of the TOML file naming it).

    Returns
    -------
    ModelSource"""
    if isinstance(ref, ModelSource):
        return ref
    if isinstance(ref, Model):
        return ref.source
    s = str(ref)
    if not is_model_file(s):
        mod = model_module(s)
        return _bundled_source(s, mod)
    p = Path(s).expanduser()
    if not p.is_absolute() and relative_to is not None:
        p = Path(relative_to) / p
    if not p.exists():
        raise ModelFileError(f"model file '{p}' does not exist")
    if p.is_dir():
        raise ModelFileError(f"model file '{p}' is a directory, not a Python file")
    if p.suffix != ".py":
        raise ModelFileError(f"model file '{p}' is not a .py file")
    p = p.resolve()
    st = p.stat()
    return _load_model_file(str(p), st.st_mtime_ns, st.st_size)


def _bundled_source(name: str, mod: ModuleType) -> ModelSource:
    return ModelSource(name=mod.NAME, ref=name, path=None, parameters=dict(mod.PARAMETERS), build=mod.build,
                       description=getattr(mod, "DESCRIPTION", ""),
                       required_parameters=getattr(mod, "required_parameters", None), module=mod)


@functools.lru_cache(maxsize=64)
def _load_model_file(path: str, mtime_ns: int, size: int) -> ModelSource:
    """Execute a model file (once per content version) and check what it defines."""
    p = Path(path)
    where = f"model file '{p}'"
    digest = hashlib.sha256(f"{path}:{mtime_ns}:{size}".encode()).hexdigest()[:12]
    modname = f"damper_casadi_user_model_{digest}"
    spec = importlib.util.spec_from_file_location(modname, p)
    if spec is None or spec.loader is None:
        raise ModelFileError(f"{where} cannot be loaded as a Python module")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod  # dataclasses and pickling look modules up by name
    try:
        with contextlib.redirect_stdout(sys.stderr):  # a print() in the file must not break --json
            spec.loader.exec_module(mod)
    except SystemExit as e:
        sys.modules.pop(modname, None)
        raise ModelFileError(f"{where} called sys.exit({e.code!r}) while loading; a model file defines NAME, "
                             f"PARAMETERS and build()") from None
    except SyntaxError as e:
        sys.modules.pop(modname, None)
        raise ModelFileError(f"{where} has a syntax error at line {e.lineno}: {e.msg}") from None
    except Exception as e:
        sys.modules.pop(modname, None)
        raise ModelFileError(f"{where} raised {type(e).__name__} while loading: {_one_line(e)}") from None
    missing = [k for k in ("NAME", "PARAMETERS", "build") if not hasattr(mod, k)]
    if missing:
        raise ModelFileError(
            f"{where} does not define {', '.join(missing)}; a model file defines NAME (a str), "
            f"PARAMETERS (a dict of ParamSpec) and build(**options) -> Topology"
        )
    name = mod.NAME
    if not (isinstance(name, str) and name.isidentifier() and not keyword.iskeyword(name) and name.isascii()
            and name[0].isalpha() and len(name) <= MAX_NAME):
        raise ModelFileError(f"{where}: NAME = {name!r} must be an ASCII identifier starting with a letter (letters, "
                             f"digits, _), at most {MAX_NAME} characters: it names the model's table in parameter "
                             f"files, the generated C and its files")
    if name == "set":
        raise ModelFileError(f"{where}: NAME = 'set' is the parameter files' own [set] table; choose another")
    if name in model_names():
        raise ModelFileError(f"{where}: NAME = {name!r} is a bundled model's name; choose another")
    params = mod.PARAMETERS
    if not isinstance(params, Mapping):
        raise ModelFileError(f"{where}: PARAMETERS must be a dict of name -> ParamSpec, got {type(params).__name__}")
    for k, v in params.items():
        if not isinstance(v, ParamSpec):
            raise ModelFileError(f"{where}: PARAMETERS[{k!r}] is {type(v).__name__}, not a ParamSpec")
        if v.name != k:
            raise ModelFileError(f"{where}: PARAMETERS[{k!r}] is named {v.name!r}; the key and the name must agree")
    if not callable(mod.build):
        raise ModelFileError(f"{where}: build is not a function")
    req = getattr(mod, "required_parameters", None)
    if req is not None and not callable(req):
        raise ModelFileError(f"{where}: required_parameters is not a function")
    desc = getattr(mod, "DESCRIPTION", "") or (mod.__doc__ or "").strip().split("\n")[0]
    return ModelSource(name=name, ref=str(p), path=p, parameters=dict(params), build=mod.build,
                       description=str(desc), required_parameters=req, module=mod)


# --- parameter sets ---------------------------------------------------------------------


def params_dir() -> Path:
    return Path(str(_models_package().__file__)).parent / "params"


def parameter_set_names() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in params_dir().glob("*.toml")))


def bundled_or_file(ref: str | Path, folder: Path, names: tuple, file_word: str, name_word: str,
                    bundled_word: str) -> Path:
    """A bundled ``<folder>/<ref>.toml`` by name, or a user's file by path; one clear error otherwise."""
    s = str(ref)
    if s in names:
        return folder / f"{s}.toml"
    p = Path(s)
    if p.suffix == ".toml" or p.exists() or "/" in s or "\\" in s:
        if not p.exists():
            raise UnknownNameError(f"{file_word} '{p}' does not exist")
        if p.is_dir():
            raise UnknownNameError(f"{file_word} '{p}' is a directory, not a TOML file")
        return p
    raise UnknownNameError(
        f"unknown {name_word} '{s}'; {bundled_word}: {', '.join(names)} (or give a path to a .toml file)"
    )


def parameter_set_path(name_or_path: str | Path) -> Path:
    """Path of a bundled set (by name) or of a user's file (by path)."""
    return bundled_or_file(name_or_path, params_dir(), parameter_set_names(), "parameter file", "parameter set",
                           "bundled sets")


@functools.lru_cache(maxsize=None)
def _bundled_specs() -> dict[str, dict[str, ParamSpec]]:
    return {name: dict(model_module(name).PARAMETERS) for name in model_names()}


def parameter_specs(model) -> dict[str, ParamSpec]:
    """What a model (a reference or a :class:`Model`) expects of each parameter."""
    if isinstance(model, Model):
        return model.specs
    return dict(resolve_model(model).parameters)


def model_options(model) -> dict[str, object]:
    """The keyword options of a model's ``build`` with their defaults."""
    return resolve_model(model).options()


def load_parameters(model, params: str | Path = DEFAULT_PARAMS, **options) -> ParameterSet:
    """Load and check the parameters a model needs.

    Parameters
    ----------
    model : str, Path or ModelSource
        The model (as :func:`resolve_model` takes it).
    params : str or Path
        A bundled parameter set (``unm_fsae_2007`` by default) or a parameter TOML file.
    **options
        The model's options (``damper="knee"``, ``inerters=True``, ...), which decide the
        parameters it needs.

    Returns
    -------
    ParameterSet
        Values in SI, checked against each parameter's quantity kind."""
    src = resolve_model(model)
    top = src.make_topology(**options)
    return _load_set(src, params, src.required(top, **options), top)


def _load_set(src: ModelSource, params, required: list[str], topology=None, overrides=None) -> ParameterSet:
    """The set ``params`` for ``src``; a parameter an option adds that the model's PARAMETERS do not
    declare (a heave element's ``chr``, a strut's ``k1f``) gets its kind from the ``topology``, so
    a file, or ``overrides`` (``--set``: strings with units, or SI numbers), can give it."""
    specs = dict(_bundled_specs())
    own = dict(src.parameters)
    if topology is not None:
        roles = topology.parameter_roles()
        for k in required:
            if k not in own:
                own[k] = ParamSpec(k, roles.get(k, "unspecified"), f"{k} (kind read from the topology)", "any")
    specs[src.name] = own
    ps = load_parameter_file(parameter_set_path(params), src.name, specs, required, parameter_set_path,
                             extra=overrides)
    from damper_casadi.plausibility import warn_implausible

    warn_implausible(ps.name, src.name, ps.values, ps.is_si)
    return ps


@functools.lru_cache(maxsize=32)
def _cached_model(ref: str, params: str, options: tuple, overrides: tuple = ()) -> "Model":
    return Model.load(ref, params=params, overrides=dict(overrides) or None, **dict(options))


class Model:
    """A model with checked parameters: topology, equations, CasADi functions.

    Use :meth:`load` (a bundled name or a model file) or :meth:`from_topology` (a topology
    built in Python). Attributes ``eom``, ``dynamics`` and ``linear`` are computed on
    first use and kept.

    Attributes
    ----------
    name : str
    topology : Topology
    parameters : ParameterSet
    options : dict
    source : ModelSource
    """

    def __init__(self, name: str, topology, parameters: ParameterSet, options: dict,
                 source: ModelSource | None = None):
        self.name = name
        self.topology = topology
        self.parameters = parameters
        self.options = dict(options)
        self.params_ref = parameters.name  # Model.load: the set's name or file path it was loaded from
        self.source = source or ModelSource(name=name, ref=name, path=None, parameters={},
                                            build=lambda: topology)
        self._check_knees()

    def _check_knees(self) -> None:
        """A multi-knee law's knees must rise (``v1 < v2 < ...``): out of order the law is not
        the curve its parameters name, under exit 0."""
        from damper_casadi.symbolic import Damper, MultiKneeLaw

        vals = self.parameters.values
        for e in self.topology.elements:
            if isinstance(e, Damper) and isinstance(e.law, MultiKneeLaw):
                try:
                    v = [float(k.subs({s: vals[s.name] for s in k.free_symbols})) for k in e.law.knees]
                except (KeyError, TypeError):
                    continue
                if any(not b > a for a, b in zip(v, v[1:])):
                    names = ", ".join(f"{k} = {x:g} m/s" for k, x in zip(e.law.knees, v))
                    raise ParameterError(f"model '{self.name}': damper '{e.name}' has its knees out of order ({names}); "
                                         f"a multi-knee law needs v1 < v2 < ...")

    @classmethod
    def load(cls, model, params: str | Path = DEFAULT_PARAMS, overrides: Mapping | None = None,
             **options) -> "Model":
        """Build ``model`` (a bundled name or a model file's path) with ``options`` and the
        parameter set ``params`` (a bundled set's name or a TOML file's path); ``overrides``
        (``--set``: name -> a string with its unit, or an SI number) replace or complete the
        set's values (the values an option adds that the set lacks)."""
        src = resolve_model(model)
        topology = src.make_topology(**options)
        pset = _load_set(src, params, src.required(topology, **options), topology, overrides)
        m = cls(src.name, topology, pset, options, src)
        ref = Path(str(params))
        # how to load this set again: a bundled set's name, or a file's absolute path
        m.params_ref = str(ref.resolve()) if str(params) not in parameter_set_names() and ref.is_file() else str(params)
        return m

    @classmethod
    def cached(cls, model, params: str | Path = DEFAULT_PARAMS, **options) -> "Model":
        """:meth:`load`, kept per process for a bundled model and set (files are re-read,
        they may change)."""
        overrides = options.pop("overrides", None) or {}
        if str(params) not in parameter_set_names() or is_model_file(model):
            return cls.load(model, params=params, overrides=overrides or None, **options)
        return _cached_model(str(model), str(params), tuple(sorted(options.items())),
                             tuple(sorted(overrides.items())))

    @classmethod
    def from_mechanics(cls, system, values: Mapping, name: str, *, up=None, coordinates: Mapping | None = None,
                       laws: Mapping | None = None, names: Mapping[str, str] | None = None, outputs=(),
                       elements=(), liftoff_width=None, specs: Mapping[str, ParamSpec] | None = None,
                       description: str = "") -> "Model":
        """A model of a ``sympy.physics.mechanics.System``: its bodies, ``LinearSpring`` and
        ``LinearDamper`` actuators on vertical linear pathways, gravity, forces and
        torques, read into a :class:`~damper_casadi.symbolic.Topology`
        (:func:`damper_casadi.symbolic.mechanics.topology_from_mechanics` says what is taken
        and what is refused), then :meth:`from_topology`. A spring down to a point that only
        the inputs move (the road) is a tyre.

        Parameters
        ----------
        system : sympy.physics.mechanics.System
        values : mapping of str to float or str
            Every parameter's value by its symbol's name: an SI number or a string with a
            unit; a spring's equilibrium length has the kind ``length``.
        name : str
            The model's name (a Python identifier).
        up : sympy.physics.vector.Vector, optional
            The vertical, fixed in ``system.frame`` (default: its ``z``).
        coordinates : mapping of str to str or Coordinate, optional
            Each coordinate's role (``"heave"``, ``"wheel"``, ...) or whole ``Coordinate``,
            by the dynamic symbol's name (labels the mode shapes).
        laws : mapping of str to damper law, optional
            A damper law by the name of a ``LinearDamper``'s damping symbol (default: linear).
        names : mapping of str to str, optional
            An element's name by its stiffness or damping symbol's name (default
            ``spring_<k>``, ``tyre_<k>``, ``damper_<c>``): the outputs' names.
        outputs : tuple of Output
            Extra outputs.
        elements : tuple, optional
            damper_casadi elements added as they are, e.g. an ``Inerter`` (which
            sympy.physics.mechanics has no actuator for), in damper_casadi's symbols
            (``symbol("x1")`` for the coordinate ``x1(t)``).
        liftoff_width : expression, optional
            Every tyre's lift-off width [N] (a symbol or a number): tyres that cannot pull.
        specs : mapping of str to ParamSpec, optional
            Kinds, descriptions and signs, as for :meth:`from_topology`.
        description : str
        """
        from damper_casadi.params import unit_registry
        from damper_casadi.symbolic.mechanics import topology_from_mechanics

        if not (isinstance(name, str) and name.isidentifier()):
            raise DamperCasadiError(f"Model.from_mechanics: name {name!r} must be a Python identifier")
        static = {}
        for k, v in dict(values).items():   # SI numbers, only to tell each pathway's upper point
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                static[k] = float(v)
            elif isinstance(v, str):
                try:
                    static[k] = float(unit_registry().Quantity(v).to_base_units().magnitude)
                except Exception:  # a bad value is reported with its kind by from_topology
                    pass
        topology, kinds = topology_from_mechanics(system, name, up=up, coordinates=coordinates, laws=laws,
                                                  names=names, outputs=outputs, values=static, elements=elements,
                                                  liftoff_width=liftoff_width, description=description)
        specs = dict(specs or {})
        for k, kind in kinds.items():
            specs.setdefault(k, ParamSpec(k, kind, f"{k} (a spring's equilibrium length)", "any"))
        return cls.from_topology(topology, values, name=name, specs=specs)

    @classmethod
    def from_topology(cls, topology, values: Mapping, name: str | None = None,
                      specs: Mapping[str, ParamSpec] | None = None) -> "Model":
        """A model of a topology built in Python, ready for ``modes()``, :class:`FitProblem`,
        root loci, random roads and :func:`~damper_casadi.codegen.export.export_c`.

        Parameters
        ----------
        topology : Topology
        values : mapping of str to float or str
            Every parameter's value: an SI number, or a string with a unit
            (``"25 kN/m"``) checked against its kind.
        name : str, optional
            The model's name (default: the topology's); a Python identifier.
        specs : mapping of str to ParamSpec, optional
            Kinds, descriptions and signs. Without a spec a parameter's kind is read from
            where it appears (:meth:`Topology.parameter_roles`); a string value then
            needs that kind, a number is taken as SI.
        """
        from damper_casadi.params import checked_bound, parse_value
        from damper_casadi.symbolic import Topology

        if not isinstance(topology, Topology):
            raise DamperCasadiError(f"Model.from_topology: expected a Topology, got {type(topology).__name__}")
        topology.validate()
        name = name or topology.name
        if not (isinstance(name, str) and name.isidentifier()):
            raise DamperCasadiError(f"Model.from_topology: name {name!r} must be a Python identifier")
        specs = dict(specs or {})
        bad = [k for k, v in specs.items() if not isinstance(v, ParamSpec)]
        if bad:
            raise DamperCasadiError(f"Model.from_topology: specs[{bad[0]!r}] is not a ParamSpec")
        used = [s.name for s in topology.parameter_symbols]
        unknown = sorted(set(values) - set(used))
        if unknown:
            raise ParameterError(f"model '{name}' has no parameter(s) {', '.join(unknown)}; "
                                 f"parameters: {', '.join(used)}")
        missing = [k for k in used if k not in values]
        if missing:
            raise ParameterError(f"model '{name}': no value for parameter(s) {', '.join(missing)}")
        roles = topology.parameter_roles()
        full_specs = {}
        vals: dict[str, float] = {}
        written: dict[str, str] = {}
        for k in used:
            spec = specs.get(k) or ParamSpec(k, roles.get(k, "unspecified"), f"{k} (kind read from the topology)",
                                             "nonnegative" if roles.get(k) in ("damping", "inertance") else "any")
            full_specs[k] = spec
            raw = values[k]
            where = Path(f"<{name} values>")
            if isinstance(raw, str) or spec.kind in ("dimensionless", "unspecified"):
                vals[k] = parse_value(where, name, k, raw, spec, "si")[0]
            elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
                # a number is SI: checked like a file's value (a search's candidates pass hundreds:
                # no unit to parse)
                vals[k] = checked_bound(f"{where}: [{name}] {k} = {f'{float(raw)!r} {spec.si_unit}'!r}",
                                        float(raw), spec)
            else:
                raise ParameterError(f"{where}: {k} = {raw!r}: expected an SI number or a string with a unit")
            written[k] = str(raw)
        pset = ParameterSet(name=f"{name}_values", model=name, convention="si", values=vals, written=written,
                            origin={k: "<from_topology>" for k in vals})
        src = ModelSource(name=name, ref=name, path=None, parameters=full_specs, build=lambda: topology,
                          description=topology.description)
        return cls(name, topology, pset, {}, src)

    # --- what each parameter is -------------------------------------------------------

    @functools.cached_property
    def specs(self) -> dict[str, ParamSpec]:
        """A :class:`ParamSpec` for every parameter the topology uses: the model's own, else
        one whose kind is read from the topology (:meth:`Topology.parameter_roles`)."""
        roles = self.topology.parameter_roles()
        own = dict(self.source.parameters)
        out = {}
        for s in self.topology.parameter_symbols:
            k = s.name
            out[k] = own.get(k) or ParamSpec(k, roles.get(k, "unspecified"), f"{k} (kind read from the topology)",
                                             "any")
        return out

    def kind(self, name: str) -> str:
        """The quantity kind of parameter ``name`` (damping, inertance, velocity, ...)."""
        try:
            return self.specs[name].kind
        except KeyError:
            raise ParameterError(f"model '{self.name}' has no parameter '{name}'; parameters: "
                                 f"{', '.join(self.specs)}") from None

    def unit(self, name: str) -> str:
        """The SI unit of parameter ``name``."""
        return KINDS[self.kind(name)][1]

    # --- derived objects ----------------------------------------------------------------

    @property
    def values(self) -> dict[str, float]:
        """Parameter values keyed by name (only those the topology uses)."""
        used = self._used_parameter_names
        return {k: v for k, v in self.parameters.values.items() if k in used}

    @functools.cached_property
    def _used_parameter_names(self) -> frozenset:
        return frozenset(s.name for s in self.topology.parameter_symbols)

    @functools.cached_property
    def eom(self):
        from damper_casadi.symbolic import derive

        return derive(self.topology)

    @functools.cached_property
    def dynamics(self):
        from damper_casadi.emit import emit

        return emit(self.eom)

    @functools.cached_property
    def linear(self):
        """Linearisation about static equilibrium at this model's parameter values."""
        return self.eom.linearise(self.values)

    def modes(self):
        """Undamped natural frequencies and mode shapes (see :mod:`damper_casadi.analysis.modes`)."""
        from damper_casadi.analysis.modes import modal_analysis
        from damper_casadi.errors import AnalysisError

        lm = self.linear
        try:
            return modal_analysis(lm.M, lm.K, self.topology.coordinates, raw_units=not self.parameters.is_si)
        except AnalysisError:
            from damper_casadi.analysis.linear import mass_matrix_problem

            why = mass_matrix_problem(self, self.values, lm.q0)
            if why:
                raise AnalysisError(why) from None
            raise

    def p(self):
        """Parameter vector in the emitted functions' order."""
        return self.eom.parameter_vector(self.values)

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"Model({self.name!r}, params={self.parameters.name!r}{', ' + opts if opts else ''})"
