"""Car parameter sets: TOML files with unit strings, parsed by pint, checked, in SI.

A parameter file looks like::

    [set]
    name = "my_car"
    base = "unm_fsae_2007"      # optional: a bundled set name or a path; override a subset
    base_model = "half_car_4dof"  # optional: start from this model's table of the base
                                  # (a model of your own borrowing a bundled car's values)
    convention = "si"           # "si" (default) converts to SI; "raw" keeps magnitudes as
                                # written (the thesis's unit-inconsistent code, see below)
    description = "..."

    [full_car_7dof]             # one table per model
    kf = "160 lbf/in"
    Mb = "235 kg"

Values are strings ``"<number or arithmetic> <unit>"`` (``"(650 - 62 - 70) lb"`` works);
plain numbers are accepted for dimensionless parameters only. Every value is checked for
its dimension (a stiffness must be a force per length) and its sign.

The ``raw`` convention exists to reproduce the thesis's Tables 4.2-4.5: its code mixes
slug masses with lbf/in stiffnesses and lb*in^2 inertias. Raw values are still checked
for dimension, but their magnitudes are used as written, unconverted, exactly as the
thesis's Matlab did. Results from a raw set are not in physical units.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from damper_casadi.errors import ParameterError

#: quantity kinds: (pint dimensionality, SI unit shown in reports, an example unit)
KINDS: dict[str, tuple[str, str, str]] = {
    "mass": ("[mass]", "kg", "'kg' or 'lb' or 'slug'"),
    "inertance": ("[mass]", "kg", "'kg' or 'slug'"),
    "inertia": ("[mass]*[length]**2", "kg*m^2", "'kg*m^2' or 'lb*in^2'"),
    "length": ("[length]", "m", "'m' or 'in'"),
    "stiffness": ("[force]/[length]", "N/m", "'N/m' or 'lbf/in'"),
    # a spring between two angles (an anti-roll bar): N*m per radian; pint reads
    # "300 N*m/deg" as 17,189 N*m/rad
    "torsional_stiffness": ("[force]*[length]", "N*m/rad", "'N*m/rad' or 'N*m/deg' or 'lbf*ft/deg'"),
    "damping": ("[force]*[time]/[length]", "N*s/m", "'N*s/m' or 'lbf*s/in'"),
    "velocity": ("[length]/[time]", "m/s", "'m/s' or 'in/s'"),
    "acceleration": ("[length]/[time]**2", "m/s^2", "'m/s^2' or 'ft/s^2'"),
    "force": ("[force]", "N", "'N' or 'lbf'"),
    "area": ("[length]**2", "m^2", "'m^2' or 'ft^2'"),
    "density": ("[mass]/[length]**3", "kg/m^3", "'kg/m^3'"),
    "time": ("[time]", "s", "'s' or 'ms'"),
    # a motion-ratio polynomial's coefficients (damper travel per wheel travel per metre of travel, ...)
    "inverse_length": ("1/[length]", "1/m", "'1/m' or '1/mm'"),
    "inverse_length_squared": ("1/[length]**2", "1/m^2", "'1/m^2' or '1/mm^2'"),
    "inverse_length_cubed": ("1/[length]**3", "1/m^3", "'1/m^3' or '1/mm^3'"),
    "dimensionless": ("", "1", "a plain number"),
    # a parameter of a user's topology without a ParamSpec whose role the topology does not
    # tell (e.g. a length inside a point's position): any unit, converted to SI base units
    "unspecified": ("", "SI", "any value with a unit, or a plain SI number"),
}

BOUNDS = ("positive", "nonnegative", "fraction", "any")


@dataclass(frozen=True)
class ParamSpec:
    """What a model expects of one parameter.

    Parameters
    ----------
    name : str
    kind : str
        One of :data:`KINDS` (mass, stiffness, damping, ...).
    description : str
    bound : {"positive", "nonnegative", "fraction", "any"}
        ``fraction``: from 0 to 1.
    """

    name: str
    kind: str
    description: str
    bound: str = "positive"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown parameter kind {self.kind!r}; allowed: {', '.join(KINDS)}")
        if self.bound not in BOUNDS:
            raise ValueError(f"unknown bound {self.bound!r}; allowed: {', '.join(BOUNDS)}")

    @property
    def si_unit(self) -> str:
        return KINDS[self.kind][1]

    @property
    def expected(self) -> str:
        dim, unit, example = KINDS[self.kind]
        if self.kind == "dimensionless":
            return "a dimensionless number"
        if self.kind == "unspecified":
            return "a value with any unit (converted to SI base units) or a plain SI number"
        article = "an" if self.kind[0] in "aeiou" else "a"
        return f"{article} {self.kind.replace('_', ' ')} ({dim}), e.g. {example}"


@functools.lru_cache(maxsize=1)
def unit_registry():
    """The pint registry (built once per process; building it costs a few tenths of a second)."""
    import pint

    return pint.UnitRegistry()


@dataclass(frozen=True)
class ParameterSet:
    """Checked parameter values of one model, in SI (or raw, see the module docstring).

    Attributes
    ----------
    name : str
        Set name (``[set] name``, or the file stem).
    model : str
    convention : {"si", "raw"}
    values : dict of str to float
        Magnitudes in SI units (``si``) or as written (``raw``).
    written : dict of str to str
        The strings as written in the file that gave each value.
    origin : dict of str to str
        The file each value came from.
    description : str
    unconverted : tuple of str
        Under ``raw``: the parameters whose magnitude as written differs from SI.
    """

    name: str
    model: str
    convention: str
    values: Mapping[str, float]
    written: Mapping[str, str] = field(default_factory=dict)
    origin: Mapping[str, str] = field(default_factory=dict)
    description: str = ""
    unconverted: tuple = ()

    @property
    def is_raw(self) -> bool:
        return self.convention == "raw"

    @property
    def is_si(self) -> bool:
        """True when every value is an SI magnitude (always for ``si``; for ``raw`` when
        nothing needed converting, e.g. the thesis's quarter car, which is SI already)."""
        return not self.unconverted

    def with_values(self, **overrides: float) -> "ParameterSet":
        """A copy with some values replaced (same convention)."""
        unknown = [k for k in overrides if k not in self.values]
        if unknown:
            raise ParameterError(
                f"parameter set '{self.name}' for model '{self.model}' has no parameter(s) "
                f"{', '.join(unknown)}; known: {', '.join(self.values)}"
            )
        vals = dict(self.values)
        vals.update({k: float(v) for k, v in overrides.items()})
        written = dict(self.written)
        origin = dict(self.origin)
        for k in overrides:
            written[k] = repr(float(overrides[k]))
            origin[k] = "<override>"
        return ParameterSet(
            self.name, self.model, self.convention, vals, written, origin, self.description, self.unconverted
        )


def _read_toml(path: Path) -> dict:
    from damper_casadi.textfile import read_toml

    return read_toml(path, "parameter file", ParameterError)


def parse_value(path: Path, section: str, key: str, raw, spec: ParamSpec, convention: str) -> tuple[float, float]:
    """Parse one value, check dimension and bound; return (value used, SI magnitude).

    The value used is the SI magnitude, or under ``raw`` the magnitude as written.
    """
    where = f"{path}: [{section}] {key} = {raw!r}"
    if isinstance(raw, bool) or not isinstance(raw, (str, int, float)):
        raise ParameterError(f"{where}: expected a string '<value> <unit>' giving {spec.expected}")
    if isinstance(raw, (int, float)):
        if spec.kind not in ("dimensionless", "unspecified"):
            raise ParameterError(
                f"{where}: a bare number has no unit; write it as a string with a unit, {spec.expected}"
            )
        value = si = float(raw)
    else:
        ureg = unit_registry()
        import pint

        if not raw.strip():
            raise ParameterError(f"{where}: is empty; expected {spec.expected}")
        try:
            qty = ureg.Quantity(raw)
        except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError) as e:
            raise ParameterError(f"{where}: cannot parse the unit ({' '.join(str(e).split())}); "
                                 f"expected {spec.expected}") from None
        except Exception as e:  # pint raises assorted errors on malformed expressions
            detail = " ".join(f"{type(e).__name__}: {e}".split())
            raise ParameterError(f"{where}: cannot parse {raw!r} ({detail}); expected {spec.expected}") from None
        if not isinstance(qty, ureg.Quantity):
            qty = ureg.Quantity(float(qty), "")
        dim = KINDS[spec.kind][0]
        if spec.kind == "unspecified":
            value = si = float(qty.to_base_units().magnitude)
        elif spec.kind == "dimensionless":
            if not qty.dimensionless:
                raise ParameterError(f"{where}: has dimension {qty.dimensionality}; expected {spec.expected}")
            value = si = float(qty.to("").magnitude)
        else:
            if not qty.check(dim):
                raise ParameterError(f"{where}: is {_describe_dimension(qty)}; expected {spec.expected}")
            si = float(qty.to(spec.si_unit).magnitude)
            value = float(qty.magnitude) if convention == "raw" else si
    return checked_bound(where, value, spec), si


def checked_bound(where: str, value: float, spec: ParamSpec) -> float:
    """``value``, checked finite and within ``spec``'s bound (``where`` begins the error)."""
    if not math.isfinite(value):
        raise ParameterError(f"{where}: is not a finite number")
    if spec.bound == "positive" and not value > 0:
        raise ParameterError(f"{where}: {spec.name} ({spec.description}) must be positive")
    if spec.bound == "nonnegative" and value < 0:
        raise ParameterError(f"{where}: {spec.name} ({spec.description}) must not be negative")
    if spec.bound == "fraction" and not 0.0 <= value <= 1.0:
        raise ParameterError(f"{where}: {spec.name} ({spec.description}) must be a fraction from 0 to 1")
    return value


def _describe_dimension(qty) -> str:
    """'a force', 'dimensionless', or the raw dimensionality of a pint quantity."""
    if qty.dimensionless:
        return "dimensionless"
    for kind, (dim, _, _) in KINDS.items():
        if dim and kind != "inertance" and qty.check(dim):
            return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}"
    return f"of dimension {qty.dimensionality}"


def load_parameter_file(
    path: Path,
    model: str,
    specs_by_model: Mapping[str, Mapping[str, ParamSpec]],
    required: list[str],
    resolve_name,
    _seen: tuple = (),
    extra: Mapping | None = None,
) -> ParameterSet:
    """Load the values of ``model`` from a parameter file (following ``base``).

    Parameters
    ----------
    path : Path
    model : str
        The model whose table is wanted.
    specs_by_model : mapping
        The parameter specs of every known model (to reject unknown tables and keys).
    required : list of str
        The parameters the model needs with its chosen options.
    resolve_name : callable
        Maps a bundled set name to its path (for ``base``).
    extra : mapping, optional
        Values over the file's (the command line's ``--set``): a string with its unit, or an SI
        number; each checked against the model's spec as a file's value is.
    """
    path = Path(path)
    if path.resolve() in _seen:
        raise ParameterError(f"parameter file '{path}': 'base' chain loops back to itself")
    data = _read_toml(path)
    meta = data.get("set", {})
    if not isinstance(meta, dict):
        raise ParameterError(f"{path}: 'set' must be a table ([set])")
    from damper_casadi.textfile import check_keys

    check_keys(meta, sorted({"name", "description", "convention", "base", "base_model", "source"}), f"{path}: [set]",
               ParameterError)
    base_set = _base_set(path, meta, model, specs_by_model, resolve_name, _seen)
    convention = _convention(path, meta, base_set)
    _check_tables(path, data, specs_by_model)
    if model not in data and base_set is None and required:
        tables = [t for t in data if t != "set"]
        raise ParameterError(
            f"{path}: no [{model}] table (the parameters of model '{model}'); the file has "
            + (", ".join(f"[{t}]" for t in tables) if tables else "no model table")
            + f". Add [{model}] with its values, or [set] base = ... to start from another set"
        )
    values: dict[str, float] = dict(base_set.values) if base_set else {}
    written: dict[str, str] = dict(base_set.written) if base_set else {}
    origin: dict[str, str] = dict(base_set.origin) if base_set else {}
    specs = specs_by_model[model]
    unconverted = set(base_set.unconverted) if base_set else set()
    for key, raw in data.get(model, {}).items():
        values[key], si = parse_value(path, model, key, raw, specs[key], convention)
        written[key] = str(raw)
        origin[key] = str(path)
        if not math.isclose(values[key], si, rel_tol=1e-12, abs_tol=0.0):
            unconverted.add(key)
        else:
            unconverted.discard(key)
    _motion_ratio_tables(path, data, model, specs, values, written, origin)
    for key, raw in (extra or {}).items():
        values[key] = _set_value(key, raw, specs, model)
        written[key] = str(raw)
        origin[key] = "--set"
        unconverted.discard(key)
    _check_motion_ratio_used(path, model, specs, required, origin)
    missing = [k for k in required if k not in values]
    if missing:
        detail = "; ".join(f"{k} ({specs[k].description}: {specs[k].expected})" if k in specs
                           else f"{k} (not in the model's PARAMETERS, so no file can give it)" for k in missing)
        raise ParameterError(f"{path}: [{model}] is missing {len(missing)} value(s): {detail}; give "
                             f"{'it' if len(missing) == 1 else 'them'} in the file, or with --set NAME=VALUE")
    return ParameterSet(
        name=str(meta.get("name") or path.stem),
        model=model,
        convention=convention,
        values=values,
        written=written,
        origin=origin,
        description=str(meta.get("description", base_set.description if base_set else "")),
        unconverted=tuple(sorted(k for k in unconverted if k in required or not required)),
    )


def _base_set(path: Path, meta: dict, model: str, specs_by_model, resolve_name, seen: tuple):
    """The set ``[set] base`` names (its ``base_model``'s table, narrowed to ``model``'s
    parameters), or None."""
    if "base_model" in meta and "base" not in meta:
        raise ParameterError(f"{path}: [set] base_model needs a base (the set whose [{meta['base_model']}] table "
                             f"to start from)")
    if "base" not in meta:
        return None
    base_ref = meta["base"]
    if not isinstance(base_ref, str):
        raise ParameterError(f"{path}: [set] base must be a string (a set name or a path)")
    if base_ref.endswith(".toml"):
        bp = Path(base_ref)
        if not bp.is_absolute():
            bp = path.parent / bp
    else:
        bp = resolve_name(base_ref)
    base_model = meta.get("base_model", model)
    if not isinstance(base_model, str) or base_model not in specs_by_model:
        raise ParameterError(
            f"{path}: [set] base_model = {base_model!r}: the model whose table of the base set to start "
            f"from; allowed: {', '.join(specs_by_model)}"
        )
    base_set = load_parameter_file(bp, base_model, specs_by_model, [], resolve_name, seen + (path.resolve(),))
    if base_model != model:  # a user model borrowing a bundled model's values by name
        mine = specs_by_model[model]
        keep = [k for k in base_set.values if k in mine]
        base_set = ParameterSet(
            base_set.name, model, base_set.convention, {k: base_set.values[k] for k in keep},
            {k: base_set.written[k] for k in keep if k in base_set.written},
            {k: f"{base_set.origin.get(k, bp)} [{base_model}]" for k in keep}, base_set.description,
            tuple(k for k in base_set.unconverted if k in keep),
        )
    return base_set


def _convention(path: Path, meta: dict, base_set) -> str:
    """``[set] convention`` (``si`` or ``raw``), the base's where not given; a set and its base share one."""
    convention = meta.get("convention")
    if base_set is not None:
        if convention is None:
            convention = base_set.convention
        elif convention != base_set.convention:
            raise ParameterError(
                f"{path}: [set] convention = {convention!r} differs from its base's "
                f"{base_set.convention!r}; a set and its base must share one convention"
            )
    convention = convention or "si"
    if convention not in ("si", "raw"):
        raise ParameterError(f"{path}: [set] convention = {convention!r}; allowed: 'si', 'raw'")
    return convention


def _motion_ratio_tables(path: Path, data: dict, model: str, specs, values, written, origin) -> None:
    """The file's ``[motion_ratio]`` (:mod:`damper_casadi.motion_ratio`) as the model's ``MR*``
    values, where the model has them (a wheel-rate model without a linkage ignores it); refused
    where the model's own table gives one of them too."""
    if "motion_ratio" not in data:
        return
    import sys

    from damper_casadi.motion_ratio import read_tables

    given = {k: v for k, v in read_tables(path, data["motion_ratio"], sys.modules[__name__]).items() if k in specs}
    both = sorted(k for k in given if k in data.get(model, {}))
    if both:
        raise ParameterError(f"{path}: {', '.join(both)} given twice, in [{model}] and by [motion_ratio]; keep one")
    for k, (v, w) in given.items():
        values[k], written[k], origin[k] = v, w, f"{path} [motion_ratio]"


def _check_motion_ratio_used(path: Path, model: str, specs, required: list[str], origin: dict) -> None:
    """A set with a ``[motion_ratio]`` curve for a model built without ``motion_ratio = true``
    would be fitted with its dampers at the wheel, the curve silently unused: refused."""
    unused = sorted(k for k, o in origin.items() if o.endswith("[motion_ratio]") and k in specs and k not in required)
    if required and unused:
        raise ParameterError(f"{path}: [motion_ratio] gives the linkage ({', '.join(unused)}), but model '{model}' is "
                             f"built without motion_ratio = true, so its springs and dampers would act at the wheel "
                             f"and the curve go unused: add --option motion_ratio=true (a problem file: "
                             f"motion_ratio = true in [model] options), or remove the table")


def _check_tables(path: Path, data: dict, specs_by_model) -> None:
    """Every table of the file a known model's, with only that model's parameters."""
    for section, table in data.items():
        if section in ("set", "motion_ratio"):
            continue
        if section not in specs_by_model:
            raise ParameterError(
                f"{path}: unknown table [{section}]; allowed: [set], [motion_ratio] and one table per model: "
                f"{', '.join('[' + m + ']' for m in specs_by_model)}"
            )
        if not isinstance(table, dict):
            raise ParameterError(f"{path}: '{section}' must be a table ([{section}])")
        specs = specs_by_model[section]
        unknown = sorted(set(table) - set(specs))
        if unknown:
            raise ParameterError(
                f"{path}: [{section}] has unknown parameter(s) {', '.join(unknown)}; "
                f"known: {', '.join(specs)}"
            )


def _set_value(key: str, raw, specs, model: str) -> float:
    """A ``--set`` value [SI]: a string with its unit, checked against the model's spec, or an SI number."""
    if key not in specs:
        raise ParameterError(f"--set {key}: model '{model}' has no parameter '{key}' with these options; "
                             f"parameters: {', '.join(sorted(specs))}")
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):  # SI already
        return float(raw)
    return parse_set_value(key, raw, specs[key])


def parse_set_value(key: str, raw, spec: ParamSpec) -> float:
    """The command line's ``--set KEY=RAW`` value [SI], checked against ``spec``; the error
    names the option as the user wrote it (``--set Iyy='140 kg': is a mass; ...``)."""
    return parse_option_value(f"--set {key}=", raw, spec)


def parse_option_value(option: str, raw, spec: ParamSpec) -> float:
    """A command-line value with its unit (``--knee "50 mm/s"``) [SI], checked against ``spec``
    (its kind and bound); the error begins with ``option`` and the value as written."""
    try:
        return parse_value(Path("--set"), "set", spec.name, raw, spec, "si")[1]
    except ParameterError as e:
        raise ParameterError(f"{option}{raw!r}: {str(e).split(f'{raw!r}: ', 1)[-1]}") from None
