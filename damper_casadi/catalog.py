"""Bundled models and parameter sets, found by name or path; the :class:`Model` bundle.

``Model.load("full_car_7dof", params="unm_fsae_2007", damper="knee")`` builds the
topology, loads and checks the parameters it needs, and derives, emits and linearises
on demand.
"""

from __future__ import annotations

import functools
import importlib
import inspect
from pathlib import Path
from types import ModuleType

from damper_casadi.errors import DamperCasadiError, UnknownNameError
from damper_casadi.params import ParameterSet, ParamSpec, load_parameter_file

DEFAULT_PARAMS = "unm_fsae_2007"


def _models_package() -> ModuleType:
    return importlib.import_module("damper_casadi.models")


def model_names() -> tuple[str, ...]:
    """Names of the bundled models, in thesis order."""
    return tuple(_models_package().MODEL_MODULES)


def model_module(name: str) -> ModuleType:
    """The factory module of a bundled model."""
    if name not in model_names():
        raise UnknownNameError(f"unknown model '{name}'; bundled models: {', '.join(model_names())}")
    return importlib.import_module(f"damper_casadi.models.{name}")


def params_dir() -> Path:
    return Path(_models_package().__file__).parent / "params"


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
def _specs_by_model() -> dict[str, dict[str, ParamSpec]]:
    return {name: dict(model_module(name).PARAMETERS) for name in model_names()}


def parameter_specs(name: str) -> dict[str, ParamSpec]:
    """What a bundled model expects of each parameter ({} for a model that is not bundled)."""
    return dict(_specs_by_model().get(name, {}))


def model_options(name: str) -> dict[str, object]:
    """The keyword options of a model's ``build`` with their defaults."""
    sig = inspect.signature(model_module(name).build)
    return {k: v.default for k, v in sig.parameters.items()}


def load_parameters(model: str, params: str | Path = DEFAULT_PARAMS, **options) -> ParameterSet:
    """Load and check the parameters ``model`` needs with ``options``."""
    mod = model_module(model)
    req_opts = {k: v for k, v in options.items() if k in inspect.signature(mod.required_parameters).parameters}
    required = mod.required_parameters(**req_opts)
    return load_parameter_file(
        parameter_set_path(params), model, _specs_by_model(), required, parameter_set_path
    )


@functools.lru_cache(maxsize=32)
def _cached_model(name: str, params: str, options: tuple) -> "Model":
    return Model.load(name, params=params, **dict(options))


class Model:
    """A bundled model with checked parameters: topology, equations, CasADi functions.

    Use :meth:`load`. Attributes ``eom``, ``dynamics`` and ``linear`` are computed on
    first use and kept.
    """

    def __init__(self, name: str, topology, parameters: ParameterSet, options: dict):
        self.name = name
        self.topology = topology
        self.parameters = parameters
        self.options = dict(options)

    @classmethod
    def load(cls, name: str, params: str | Path = DEFAULT_PARAMS, **options) -> "Model":
        """Build model ``name`` with ``options`` and parameter set ``params`` (name or path)."""
        mod = model_module(name)
        allowed = model_options(name)
        bad = sorted(set(options) - set(allowed))
        if bad:
            raise DamperCasadiError(
                f"model '{name}' has no option(s) {', '.join(bad)}; options: "
                + ", ".join(f"{k}={v!r}" for k, v in allowed.items())
            )
        for k, v in options.items():
            default = allowed[k]
            if isinstance(default, bool) and not isinstance(v, bool):
                raise DamperCasadiError(f"model '{name}': option {k}={v!r} must be true or false")
        topology = mod.build(**options)
        pset = load_parameters(name, params, **options)
        return cls(name, topology, pset, options)

    @classmethod
    def cached(cls, name: str, params: str | Path = DEFAULT_PARAMS, **options) -> "Model":
        """:meth:`load`, kept per process for a bundled set (a file's set is re-read, it may change)."""
        if str(params) not in parameter_set_names():
            return cls.load(name, params=params, **options)
        return _cached_model(name, str(params), tuple(sorted(options.items())))

    @property
    def values(self) -> dict[str, float]:
        """Parameter values keyed by name (only those the topology uses)."""
        used = {s.name for s in self.topology.parameter_symbols}
        return {k: v for k, v in self.parameters.values.items() if k in used}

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

        lm = self.linear
        return modal_analysis(lm.M, lm.K, self.topology.coordinates, raw_units=not self.parameters.is_si)

    def p(self):
        """Parameter vector in the emitted functions' order."""
        return self.eom.parameter_vector(self.values)

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"Model({self.name!r}, params={self.parameters.name!r}{', ' + opts if opts else ''})"
