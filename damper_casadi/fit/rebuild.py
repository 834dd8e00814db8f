"""A fit rebuilt from its result file alone: the embedded :class:`~damper_casadi.fit.spec.FitSpec`,
its input files checked against their digests.

``export-c --fitted R.json`` and ``solve R.json`` (the same fit again) read a result through
:func:`problem_from_result`. An input file that has changed since the fit, or is gone, is never
used in silence: the problem file is not needed (the spec holds what it said), a lap CSV is
replaced by the copy the result embeds, a parameter file by the values the result records; a
model file or a tyre file that has changed is refused, naming it. Each such decision is one
:class:`RebuildNote` (the command line prints it as ``damper-casadi: note: ...``).
"""

from __future__ import annotations

import base64
import dataclasses
import gzip
import tempfile
import warnings
from pathlib import Path

from damper_casadi.errors import ParameterError
from damper_casadi.fit.spec import MAX_EMBEDDED_LAP, FitSpec, embedded_lap, file_digest, input_state  # noqa: F401


class RebuildNote(UserWarning):
    """One line saying what a rebuild from a result file did about an input file that changed."""


def result_spec(d: dict, path: Path) -> FitSpec | None:
    """The spec a result file embeds, or None for a result written before results did."""
    rec = d.get("spec") if isinstance(d, dict) else None
    if not rec:
        return None
    return FitSpec.from_dict(rec, f"result file '{path}': spec")


def _kind_of(file: str, spec: FitSpec) -> str:
    p = Path(file)
    if p == Path(spec.path).resolve():
        return "problem file"
    if str(spec.lap_source).lower().endswith(".csv") and p == Path(spec.lap_source).resolve():
        return "lap file"
    if p.suffix.lower() == ".py":
        return "model file"
    if p.suffix.lower() == ".tir":
        return "tyre file"
    return "parameter file"


def _note(msg: str) -> None:
    warnings.warn(msg, RebuildNote, stacklevel=3)


def checked_spec(d: dict, path: Path) -> tuple[FitSpec, Path | None]:
    """The result's spec with each input file checked against its digest: ``(spec, lap CSV)``,
    the lap CSV being the result's embedded copy (a temporary file) where the fit's has changed
    or is gone. The caller removes that file's folder.

    Raises
    ------
    ParameterError
        The result holds no spec; a model or tyre file has changed or is gone; the lap file has
        and the result embeds no copy; a parameter file is gone and the result's values do not
        rebuild the car."""
    from damper_casadi.fit.result import FitResult

    FitResult.from_dict(d, f"result file '{path}'")  # a fit's result at all (else it says what is missing)
    spec = result_spec(d, path)
    if spec is None:
        raise ParameterError(f"result file '{path}' holds no fit spec (written by damper_casadi 0.2.0 or before): solve "
                             f"its problem again with 'damper-casadi solve PROBLEM --out DIR' to get one that does")
    lap_csv = None
    for file, digest in spec.digests:
        state = input_state(file, digest)
        if state == "same":
            continue
        kind = _kind_of(file, spec)
        was = "is gone" if state == "gone" else "has changed since the fit"
        if kind == "problem file":
            _note(f"{kind} '{file}' {was}: using the fit's own description, which result file '{path}' holds")
        elif kind == "lap file":
            lap_csv = _lap_copy(d, path, file, was)
        elif kind == "parameter file":
            spec = _values_from_result(spec, d, path, file, was, state)
        else:
            raise ParameterError(f"result file '{path}': its {kind} '{file}' {was}, and a fit cannot be rebuilt "
                                 f"without it (the result does not hold it): restore it, or solve the problem again")
    return spec, lap_csv


def _lap_copy(d: dict, path: Path, file: str, was: str) -> Path:
    """The result's copy of its lap CSV, written to a temporary folder."""
    import hashlib

    rec = d.get("lap_csv") or {}
    if not rec.get("csv_gzip_base64"):
        raise ParameterError(f"result file '{path}': its lap file '{file}' {was}, and the result holds no copy of it "
                             f"(a lap over {MAX_EMBEDDED_LAP // 1_000_000} MB is not embedded): restore it")
    raw = gzip.decompress(base64.b64decode(rec["csv_gzip_base64"]))
    if hashlib.sha256(raw).hexdigest() != rec.get("sha256"):
        raise ParameterError(f"result file '{path}': its copy of the lap file '{file}' does not match its digest")
    folder = Path(tempfile.mkdtemp(prefix="damper_casadi_lap_"))
    out = folder / str(rec.get("name") or "lap.csv")
    out.write_bytes(raw)
    _note(f"lap file '{file}' {was}: using the copy of the lap that result file '{path}' holds")
    return out


def _values_from_result(spec: FitSpec, d: dict, path: Path, file: str, was: str, state: str) -> FitSpec:
    """The spec with every parameter value the result records fixed (a changed or missing
    parameter file); a missing one is replaced by the bundled default set under them."""
    from damper_casadi.catalog import DEFAULT_PARAMS

    values = {**(d.get("fixed") or {}), **(d.get("params") or {})}
    if not values:
        raise ParameterError(f"result file '{path}': its parameter file '{file}' {was} and the result records no "
                             "parameter values: restore it")
    spec = spec.with_fixed(values)
    if state == "gone" and Path(spec.params).resolve() == Path(file):
        spec = dataclasses.replace(spec, params=DEFAULT_PARAMS)
    _note(f"parameter file '{file}' {was}: using the parameter values result file '{path}' records")
    return spec


def problem_from_result(d: dict, path: str | Path, at_fit_step: bool = True, lap_file=None):
    """The fit of a result file, rebuilt from the spec it embeds.

    Parameters
    ----------
    d : dict
        The result file's data.
    path : str or Path
        Where it was read from (errors and notes name it).
    at_fit_step : bool
        ``True``: on the step the fit was solved at (no step check runs: what an export wants);
        ``False``: as the spec says (``dt = "auto"`` chooses the step again when solved).
    lap_file : str or Path, optional
        A lap CSV in place of the fit's.

    Returns
    -------
    FitProblem
        Started where the fit started; its ``spec`` is the result's.
    """
    import shutil

    from damper_casadi.errors import DamperCasadiError
    from damper_casadi.fit.problem_file import build_problem, make_lap

    path = Path(path)
    spec, lap_csv = checked_spec(d, path)
    try:
        lap = None
        if lap_file is None and lap_csv is not None:
            lap = make_lap(str(lap_csv), spec.dt, None, spec.quick)
        try:  # (the spec keeps the digests the fit recorded; another lap file gets its own)
            prob = build_problem(spec, lap_file=lap_file, lap=lap)
        except DamperCasadiError as e:
            raise type(e)(f"result file '{path}': its fit cannot be rebuilt: {e}") from None
    finally:
        if lap_csv is not None:
            shutil.rmtree(lap_csv.parent, ignore_errors=True)
    if at_fit_step:
        step = ((d.get("provenance") or {}).get("step") or {}).get("chosen_s") \
            or (d.get("options") or {}).get("dt")
        while step and prob.lap.dt > float(step) * (1 + 1e-9):  # halved as the fit halved it
            prob = prob.at_step(prob.lap.dt / 2)
        object.__setattr__(prob, "auto_step", False)
        prob._cache["checked"] = prob  # its step passed its check when it was fitted
    return prob
