"""One description of a fit: :class:`FitSpec`, what problem files, ``--set``/``--dt``/``--lap``,
the Python API and result files all produce and read.

A spec is frozen and serialisable (:meth:`FitSpec.to_dict` / :meth:`FitSpec.from_dict`, JSON- and
TOML-ready). It names the car (model, parameter set, options, fixed values), the lap and road,
the objective, the free parameters with their bounds and starts, the constraints and the
solver; its defaults are declared here, once, and :data:`CHOICES` lists the allowed values the
readers' error messages quote. :func:`with_digests` records the SHA-256 of every input file
whose content reaches the fit's numbers, so that a result that embeds its spec can tell an
edited or missing file from the one it was fitted with (:mod:`damper_casadi.fit.rebuild`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from damper_casadi.errors import ParameterError

#: the spec format a result file embeds (``spec["format"]``)
SPEC_FORMAT = 1

#: what a problem file gets without [solver] transcription / integrator: what the bundled
#: problems use (the whole lap and its adjoint as compiled C calls; an L-stable step, so the
#: damping bounds are what a damper can do, not RK4's stability limit)
DEFAULT_TRANSCRIPTION = "single_shooting"
DEFAULT_INTEGRATOR = "radau2"
#: dt = "auto" starts here [s] and halves until the step check passes (fit.problem.choose_step)
AUTO_DT_START = 0.005

#: the allowed values of the spec's string fields (the problem file's [solver] keys)
CHOICES = {
    "transcription": ("single_shooting", "multiple_shooting"),
    "hessian": ("limited-memory", "exact", "gauss-newton"),
    "quick_hessian": ("limited-memory", "exact", "gauss-newton"),
    "compile": ("auto", "always", "never"),
}


@dataclass(frozen=True)
class FitSpec:
    """A fit, described whole (no model built, nothing simulated).

    Parameters
    ----------
    path : Path
        The problem file it was read from (its directory resolves relative paths).
    name, description : str
        The problem's name (it names output files) and one line about it.
    model : str
        A bundled model's name or the path of a model file.
    params : str
        A bundled parameter set's name or the path of a parameter file.
    options : dict
        The model's build options (``damper = "knee"``, ...).
    lap_source : str
        ``default``, ``quick``, ``slalom``, ``straight``, ``skidpad`` or the path of a lap CSV.
    lap_speed : float, optional
        A ``straight`` lap's speed [m/s] (None: :data:`~damper_casadi.fit.problem_file.STRAIGHT_SPEED`).
    dt : float
        The step [s]; with ``dt_auto`` the first one tried.
    road : dict
        The ``[road]`` table (lengths in SI).
    free : dict
        Free parameter -> ``(lower, upper, initial or None)`` [SI].
    fixed : dict
        Parameter values [SI] replacing the set's (``overrides`` among them).
    quick : bool
        The lap cut to its first second (``run --quick``).
    duration : float, optional
        The lap cut to its first ``duration`` seconds (a study's short laps).
    digests : tuple
        ``(path, sha256 hex)`` of each input file (:func:`with_digests`).

    The solver's fields (``transcription``, ``integrator``, ``newton_iterations``, ...) are the
    problem file's ``[solver]`` keys, with the same names and defaults.
    """

    path: Path
    name: str
    description: str
    model: str
    params: str
    options: dict
    lap_source: str
    dt: float
    road: dict
    free: dict
    fixed: dict
    c2_le_c1: bool = False
    wheel_travel: float | None = None
    steps_per_interval: int = 50
    hessian: str = "limited-memory"
    max_iter: int = 200
    transcription: str = DEFAULT_TRANSCRIPTION
    inputs: dict = field(default_factory=dict)  # input name -> source string
    objective: object = None  # an objectives.Objective (None: the thesis's ||dW||)
    integrator: str = DEFAULT_INTEGRATOR
    newton_iterations: int = 3
    newton_jacobian: str = "frozen"
    step_derivatives: str = "implicit"
    initial_state: str = "equilibrium"
    settle: float = 0.0
    damper_constraints: object = None
    tol: float = 1e-8
    polish: bool = True
    threads: int = 2
    overrides: dict = field(default_factory=dict)  # --set values [SI], also in ``fixed``
    quick_hessian: str | None = None  # the Hessian on the quick lap (None: ``hessian``)
    compile: str = "auto"  # the lap's sweeps as generated C: auto (long laps) | always | never
    dt_auto: bool = True  # dt = "auto": ``dt`` is the first step tried, halved until the check passes
    quick: bool = False
    duration: float | None = None
    ipopt_options: tuple = ()
    digests: tuple = ()
    lap_speed: float | None = None
    clicks: tuple = ()  # (axle, damper map path, motion ratio): [free] kind = "click"

    # --- variants -------------------------------------------------------------------------

    def with_fixed(self, values: dict) -> "FitSpec":
        """The spec with ``values`` [SI] among its fixed parameters (free ones are left out)."""
        values = {k: float(v) for k, v in (values or {}).items() if k not in self.free}
        return dataclasses.replace(self, fixed={**self.fixed, **values}) if values else self

    def with_starts(self, starts: dict) -> "FitSpec":
        """The spec with its free parameters started at ``starts`` [SI], clipped into their bounds."""
        free = {}
        for name, (lo, hi, ini) in self.free.items():
            if starts and name in starts and starts[name] is not None and math.isfinite(float(starts[name])):
                ini = min(max(float(starts[name]), lo), hi)
            free[name] = (lo, hi, ini)
        return dataclasses.replace(self, free=free)

    def with_lap(self, lap_file: str | Path | None) -> "FitSpec":
        """The spec on the lap CSV ``lap_file`` (``None`` keeps its own)."""
        if lap_file is None:
            return self
        return dataclasses.replace(self, lap_source=str(Path(lap_file).resolve()))

    # --- serialisation --------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The spec as JSON-ready data (:meth:`from_dict` reads it back).

        Raises
        ------
        ParameterError
            An objective term made in Python (a :class:`~damper_casadi.fit.objectives.CallableTerm`)
            has no description a file can hold."""
        d: dict = {"format": SPEC_FORMAT}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "path":
                v = str(v)
            elif f.name == "free":
                v = {k: [lo, None if math.isinf(hi) else hi, ini] for k, (lo, hi, ini) in v.items()}
            elif f.name == "objective":
                v = objective_record(v, self.name)
            elif f.name == "damper_constraints":
                v = None if v is None else {k: (list(x) if isinstance(x, tuple) else x)
                                            for k, x in dataclasses.asdict(v).items()}
            elif f.name in ("ipopt_options", "digests", "clicks"):
                v = [list(x) for x in v]
            d[f.name] = v
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "fit spec") -> "FitSpec":
        """A spec from :meth:`to_dict`'s data.

        Parameters
        ----------
        d : dict
            The data (a result file's ``spec``).
        where : str
            What names it in an error (the file it was read from).
        """
        if not isinstance(d, dict) or d.get("format") != SPEC_FORMAT:
            raise ParameterError(f"{where}: not a fit spec of format {SPEC_FORMAT} (got "
                                 f"{d.get('format') if isinstance(d, dict) else type(d).__name__!r})")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names - {"format"})
        if unknown:
            raise ParameterError(f"{where}: unknown field(s) {', '.join(unknown)}; a newer version wrote it?")
        kw = {k: v for k, v in d.items() if k in names}
        try:
            kw["path"] = Path(kw["path"])
            kw["free"] = {k: (float(lo), math.inf if hi is None else float(hi), None if ini is None else float(ini))
                          for k, (lo, hi, ini) in kw["free"].items()}
            kw["objective"] = objective_from_record(kw.get("objective"), where)
            if kw.get("damper_constraints") is not None:
                from damper_casadi.fit.damper_constraints import DamperConstraints

                dc = dict(kw["damper_constraints"])
                if "velocities" in dc:
                    dc["velocities"] = tuple(dc["velocities"])
                kw["damper_constraints"] = DamperConstraints(**dc)
            kw["ipopt_options"] = tuple(tuple(x) for x in kw.get("ipopt_options", ()))
            kw["digests"] = tuple(tuple(x) for x in kw.get("digests", ()))
            kw["clicks"] = tuple(tuple(x) for x in kw.get("clicks", ()))
            return cls(**kw)
        except (KeyError, TypeError, ValueError) as e:
            raise ParameterError(f"{where}: a field is missing or malformed ({type(e).__name__}: {e})") from None

    def digest(self) -> str:
        """SHA-256 (hex) of the spec and its input files' digests: what a journal keys on."""
        text = json.dumps(self.to_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def objective_record(objective, name: str = "problem") -> list | None:
    """An objective's terms as tables (``kind`` and options), or None for the thesis's default."""
    if objective is None:
        return None
    from damper_casadi.fit.objectives import CallableTerm

    out = []
    for t in objective.terms:
        if isinstance(t, CallableTerm):
            raise ParameterError(f"problem '{name}': its objective has a CallableTerm (a Python function), which a "
                                 f"spec cannot hold; describe the term by kind to record the fit")
        rec: dict = {"kind": t.kind}
        for f in dataclasses.fields(t):
            v = getattr(t, f.name)
            if f.init and v is not None:  # (None: the option's default, which the reader gives)
                rec[f.name] = list(v) if isinstance(v, tuple) else v
        out.append(rec)
    return out


def objective_from_record(rec, where: str):
    """:func:`objective_record`'s tables as an Objective (None stays None)."""
    if rec is None:
        return None
    from damper_casadi.fit.objectives import Objective
    from damper_casadi.fit.objectives.base import term_from_dict

    terms = []
    for i, t in enumerate(rec):
        t = dict(t)
        rel = t.pop("relative_to", None)
        terms.append(term_from_dict(t, f"{where}: objective term {i}", Path(rel) if rel else None))
    return Objective(tuple(terms))


def with_digests(spec: FitSpec) -> FitSpec:
    """The spec with the SHA-256 of each of its input files
    (:func:`input_files`; a missing file is not listed)."""
    out = []
    for p in input_files(spec):
        p = Path(p)
        if p.is_file():
            out.append((str(p.resolve()), file_digest(p)))
    return dataclasses.replace(spec, digests=tuple(out))


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def input_state(file: str | Path, digest: str) -> str:
    """An input file against the digest it was read with: ``"same"``, ``"changed"`` or ``"gone"``."""
    if not Path(file).is_file():
        return "gone"
    return "changed" if file_digest(file) != digest else "same"


def input_files(spec: FitSpec, lap_file: str | Path | None = None) -> list[Path]:
    """Every file whose content reaches a fit's numbers: the problem file, a model file, the
    parameter file and each file of its ``[set] base`` chain, the lap CSV (``lap_file`` or the
    problem's) and the ``.tir`` files its objective terms name. A journal keyed on their
    contents (:func:`content_digest`) never reuses a row solved from other contents."""
    from damper_casadi import catalog
    from damper_casadi.fit.objectives.grip import tyre_path
    from damper_casadi.textfile import read_toml

    files = [Path(spec.path)]
    if catalog.is_model_file(spec.model):
        files.append(Path(spec.model))
    params = spec.params
    seen: set = set()
    while params and params not in catalog.parameter_set_names() and Path(params).exists():
        pp = Path(params).resolve()
        if pp in seen:  # a loop: the parameter reader refuses it by name
            break
        seen.add(pp)
        files.append(pp)
        base = (read_toml(pp, "parameter file", ParameterError).get("set") or {}).get("base")
        if not (isinstance(base, str) and base.endswith(".toml")):
            break
        params = str(pp.parent / base) if not Path(base).is_absolute() else base
    files += [Path(m) for _, m, _ in getattr(spec, "clicks", ())]  # the damper maps a click fit reads
    lap = lap_file if lap_file is not None else (spec.lap_source if str(spec.lap_source).endswith(".csv") else None)
    if lap is not None and Path(lap).exists():
        files.append(Path(lap))
    for term in getattr(spec.objective, "terms", None) or ():
        for attr in ("front_tyre", "rear_tyre"):
            ref = getattr(term, attr, None)
            if isinstance(ref, str) and ref.lower().endswith(".tir"):
                tp = tyre_path(ref, getattr(term, "relative_to", None))
                if tp.exists():
                    files.append(tp)
    return files


def content_digest(paths) -> bytes:
    """A SHA-256 digest of the files' contents, in order (a missing file counts as empty)."""
    import hashlib

    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        h.update(p.read_bytes() if p.exists() else b"")
        h.update(b"\0")
    return h.digest()


#: result files hold the lap CSV they were fitted on up to this size [bytes] (gzip-compressed
#: in the file; a 127 s log at 20 Hz is about 100 kB)
MAX_EMBEDDED_LAP = 8_000_000


def embedded_lap(spec: FitSpec | None) -> dict | None:
    """The lap CSV a fit of ``spec`` read, for its result file to embed (``None`` for the
    bundled laps, which the package makes, and for a CSV over :data:`MAX_EMBEDDED_LAP`)."""
    if spec is None or not str(spec.lap_source).lower().endswith(".csv"):
        return None
    path = Path(spec.lap_source)
    if not path.is_file() or path.stat().st_size > MAX_EMBEDDED_LAP:
        return None
    import base64
    import gzip

    raw = path.read_bytes()
    return {"name": path.name, "sha256": file_digest(path),
            "csv_gzip_base64": base64.b64encode(gzip.compress(raw, mtime=0)).decode("ascii")}
