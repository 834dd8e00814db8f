"""``damper-casadi export-c``: C sources, header, shared library, manifest and a standalone example.

Everything is written into a private temporary folder beside ``out`` and moved into place
only when complete, so a failed export leaves nothing half-written.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from damper_casadi._version import __version__
from damper_casadi.codegen import matlab
from damper_casadi.codegen.functions import (
    export_parameter_vector,
    input_units,
    model_functions,
    parameter_order,
    parameter_units,
    problem_functions,
    state_units,
)
from damper_casadi.codegen.template import fill_template
from damper_casadi.compiled.build import CFLAGS, SHARED_FLAGS, compile_files, compiler, open_library
from damper_casadi.errors import CodegenError
from damper_casadi.textfile import place_staged, read_json

#: what ``export-c --target`` makes besides the C library: MATLAB's MEX gateway, Simulink
#: S-functions (:mod:`damper_casadi.codegen.matlab`), an FMI 2.0 FMU (:mod:`damper_casadi.codegen.fmu`)
EXPORT_TARGETS = (*matlab.TARGETS, "fmu")
CHECK_RTOL = 1e-12
#: the exported simulation against CVODES (rtol 1e-10) over the lap's first seconds: each
#: state's RMS difference relative to that state's RMS. A step that diverges or follows the
#: wrong dynamics is off by 1 or more; a stable step's integration error stays well inside
#: (5 ms: 0.8 % for the bundled knee fit, 7 % for a massless node's velocity behind an inerter)
REFERENCE_RTOL = 0.1
REFERENCE_SECONDS = 2.0


def _c_name(name: str) -> str:
    """``name`` as part of a C identifier."""
    import re

    return re.sub(r"\W", "_", name)


def _fitted_values(d, path: Path, model) -> dict:
    """Parameter values from a fit's result ``d`` (the JSON of ``solve --out``, read from
    ``path``): its ``fixed`` and ``params``."""
    if not isinstance(d, dict) or not isinstance(d.get("params"), dict):
        raise CodegenError(f"fitted-result file '{path}' has no 'params' object (write one with "
                           "'damper-casadi solve PROBLEM --out DIR')")
    if d.get("success") is not True:
        raise CodegenError(f"fitted-result file '{path}': the fit did not converge (status "
                           f"{d.get('status', 'unknown')}); its parameters are a last iterate, not a result: "
                           f"solve it again before exporting it")
    vals = {}
    for key in ("fixed", "params"):
        for k, v in (d.get(key) or {}).items():
            if k not in model.dynamics.param_names:
                if key == "fixed":
                    continue  # the set's values of parameters this build of the model does not use
                raise CodegenError(f"fitted-result file '{path}': {key}.{k} is not a parameter of model "
                                   f"'{model.name}'; parameters: {', '.join(model.dynamics.param_names)}")
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise CodegenError(f"fitted-result file '{path}': {key}.{k} = {v!r} is not a finite number")
            vals[k] = float(v)
    return vals


def fitted_provenance(d, path: Path) -> dict | None:
    """What a fit's result ``d`` (read from ``path``) records of the fit's car
    (``provenance``: model, set, options, integrator, step, lap, problem file), or None for
    a result written before it did."""
    prov = d.get("provenance") if isinstance(d, dict) else None
    if prov is None:
        return None
    if not isinstance(prov, dict) or not isinstance(prov.get("model"), str) or not isinstance(prov.get("params"), str) \
            or not isinstance(prov.get("options", {}), dict):
        raise CodegenError(f"fitted-result file '{path}': 'provenance' must be a table with the strings 'model' and "
                           "'params' and the table 'options' (as 'damper-casadi solve --out' writes it)")
    return prov


def _from_provenance(model_ref, params, problem, lap_file, options, quick, d, fitted: Path):
    """(model, params, problem, lap_file, options, quick, the fit's problem for the car's
    integrator and inputs) completed from the fitted result ``d``'s provenance; a flag that
    contradicts it is an error naming both."""
    prov = fitted_provenance(d, fitted)
    if prov is None:
        if model_ref is None:
            raise CodegenError(f"fitted-result file '{fitted}' does not record its model (written by an older "
                               "version): name the model, e.g. 'export-c full_car_7dof --problem PROBLEM --fitted "
                               f"{fitted}', or solve it again")
        return model_ref, params, problem, lap_file, options, quick, None
    from damper_casadi.catalog import Model, resolve_model

    where = f"fitted-result file '{fitted}'"
    if model_ref is not None and not isinstance(model_ref, Model):
        mine = resolve_model(model_ref)
        theirs = resolve_model(prov["model"])
        same_file = mine.path is not None and theirs.path is not None and \
            Path(mine.path).resolve() == Path(theirs.path).resolve()
        if mine.ref != theirs.ref and not same_file:
            raise CodegenError(f"model '{model_ref}' conflicts with {where}, a fit of model '{prov['model']}' "
                               "(leave the model out)")
    if params is not None and str(params) != prov["params"] and \
            str(Path(str(params)).resolve()) != prov["params"]:
        raise CodegenError(f"--params {params} conflicts with {where}, fitted with the parameter set "
                           f"'{prov['params']}' (leave --params out)")
    rec = dict(prov.get("options") or {})
    for k, v in (options or {}).items():
        if k in rec and rec[k] != v:
            raise CodegenError(f"--option {k}={v} conflicts with {where}, fitted with {k}={rec[k]!r} "
                               "(leave --option out)")
    fit_problem = None
    pf = prov.get("problem_file")
    if problem is None and isinstance(pf, str) and Path(pf).is_file():
        fit_problem = pf
    # with --problem, the problem file gives the options (checked against the model there)
    opts = options if problem is not None or isinstance(model_ref, Model) else rec
    return (prov["model"] if not isinstance(model_ref, Model) else model_ref), None, problem, \
        lap_file if lap_file is not None else prov.get("lap_file"), opts, quick or bool(prov.get("quick")), fit_problem


def _setup(model_ref, params, problem, lap_file, options, fitted, quick, inputs=None, sets=None):
    """The model, the problem (or None), the lap and roads of the simulation, fixed values,
    and the problem whose car and inputs the export rebuilds (a fitted result's own)."""
    from damper_casadi.catalog import DEFAULT_PARAMS, Model, resolve_model
    from damper_casadi.fit.problem import FitProblem
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec, make_lap, make_roads

    prob = None
    car_problem = None
    scenarios: list = []
    fit = read_json(Path(fitted), "fitted-result file", CodegenError) if fitted is not None else None
    if fitted is not None:
        own_lap = lap_file
        model_ref, params, problem, lap_file, options, quick, own = _from_provenance(
            model_ref, params, problem, lap_file, options, quick, fit, Path(fitted))
        if problem is None and isinstance(fit, dict) and fit.get("spec"):
            # the fit's own spec, embedded in the result, gives the car, integrator, step, lap and
            # roads: never the problem file as it reads now
            from damper_casadi.fit.rebuild import problem_from_result

            car_problem = problem_from_result(fit, Path(fitted), at_fit_step=True, lap_file=own_lap)
        elif own is not None:  # an older result: its problem file as it is now
            import warnings

            from damper_casadi.fit.rebuild import RebuildNote

            warnings.warn(f"fitted-result file '{fitted}' holds no fit spec (an older result): its problem file "
                          f"'{own}' is read as it is now; solve it again to record the fit whole", RebuildNote,
                          stacklevel=2)
            car_problem = build_problem(load_problem_spec(own), lap_file=lap_file, quick=quick).checked()
    if model_ref is None and problem is None:
        raise CodegenError("name a model (or give --problem, or --fitted with a result file that records its model)")
    if isinstance(problem, FitProblem):
        if isinstance(model_ref, Model) and problem.model is not model_ref:
            raise CodegenError(f"problem '{problem.name}' is a fit of another Model object than the one given")
        prob = problem
        model = prob.model
        lap, roads = prob.fit_inputs()
    elif problem is not None:
        spec = load_problem_spec(problem)
        if model_ref is None:
            model_ref = spec.model
        mine = model_ref.source.ref if isinstance(model_ref, Model) else resolve_model(model_ref).ref
        if resolve_model(spec.model).ref != mine:
            raise CodegenError(f"problem '{spec.name}' is a fit of model '{spec.model}', not '{mine}'")
        if params is not None and str(params) != spec.params:
            raise CodegenError(f"--params {params} conflicts with problem '{spec.name}', whose parameter set is "
                               f"'{spec.params}' (leave --params out)")
        if options:
            raise CodegenError("model options come from the problem file when --problem is given")
        if sets:
            from damper_casadi.fit.problem_file import parameter_overrides, with_overrides

            spec = with_overrides(spec, parameter_overrides(spec, sets))
        built = build_problem(spec, lap_file=lap_file, quick=quick)
        if hasattr(built, "scenarios"):  # several events: each scenario's objective, the first's lap for the example
            scenarios = [(name, p.checked()) for name, _, p in built.scenarios]
            prob = scenarios[0][1]
        else:
            prob = built.checked()  # on the step a fit would take
        model = prob.model
        lap, roads = prob.fit_inputs()
    elif car_problem is not None:
        model = car_problem.model
        lap, roads = car_problem.fit_inputs()
    else:
        if isinstance(model_ref, Model):
            if params is not None or options or sets:
                raise CodegenError("params, options and --set values come with the Model object; give them to "
                                   "Model.load instead")
            model = model_ref
        else:
            model = Model.load(model_ref, params=params or DEFAULT_PARAMS, overrides=sets or None, **(options or {}))
        lap = make_lap("default", 0.005, lap_file, quick=quick)
        roads = make_roads({}, lap, model, inputs)
    fixed = None
    if fitted is not None:
        fixed = dict(model.values)
        for p in (prob, car_problem):
            if p is not None:
                fixed.update(p.base_values())
        fixed.update(_fitted_values(fit, Path(fitted), model))
    return model, prob, lap, roads, fixed, (prob or car_problem), scenarios


def _example_source(lib: str, model, steps: int, fixed: bool, integrator: str = "rk4") -> str:
    """``example_main.c``: the template ``templates/example_main.c`` filled for ``model``."""
    dyn = model.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    return fill_template("example_main.c", version=__version__, integrator=integrator, model=model.name,
                         steps=steps, sim=f"{lib}_simulate", lib=lib, nx=nx, nu=nu, npar=npar,
                         ny=len(dyn.output_names),
                         p_doc="" if fixed else f"p ({npar} values, the PARAMETERS order), ",
                         names=", ".join(f'"{n}"' for n in dyn.state_names),
                         units=", ".join(f'"{u}"' for u in state_units(model)),
                         p_decl="" if fixed else f"  double p[{npar}];\n",
                         p_read="" if fixed else "  if (read_values(f, p, NP) != 0) return fail(path, \"p\");\n",
                         args="x0, U, p, &h" if not fixed else "x0, U, &h")


def _write_example_inputs(path: Path, model, x0, p, h, U, fixed: bool, u_last=None, theta=None,
                          theta_names=()) -> None:
    """Every input the exported functions take, in the order the example reads them: x0, p
    (unless fixed), h, U; then u_last and, with a problem, theta (the objective's)."""
    dyn = model.dynamics
    lines = [f"# damper_casadi example inputs for model '{model.name}'",
             f"# x0 ({dyn.nx}): {' '.join(dyn.state_names)}"]
    if not fixed:
        lines.append(f"# p ({len(p)}, the model's PARAMETERS order): {' '.join(parameter_order(model))}")
    lines += ["# h [s]", f"# U: {U.shape[1]} lines of {' '.join(dyn.input_names)}"]
    if u_last is not None:
        lines.append(f"# u_last (1 line): the inputs at the last sample, {' '.join(dyn.input_names)}")
    if theta is not None:
        lines.append(f"# theta (1 line): the free parameters of the objective functions, {' '.join(theta_names)}")
    body = [" ".join(f"{v:.17g}" for v in x0)]
    if not fixed:
        body.append(" ".join(f"{v:.17g}" for v in p))
    body.append(f"{h:.17g}")
    body += [" ".join(f"{v:.17g}" for v in col) for col in U.T]
    if u_last is not None:
        body.append(" ".join(f"{v:.17g}" for v in u_last))
    if theta is not None:
        body.append(" ".join(f"{v:.17g}" for v in theta))
    path.write_text("\n".join(lines + body) + "\n")


#: a function whose work arrays exceed this many bytes is marked in the header: allocate them
#: on the heap (as example_main.c does), not on a stack
STACK_BYTES = 64 * 1024


def header_comment(lib: str, exported: list) -> str:
    """A comment for the top of ``<lib>.h``: per function, each argument's name, shape,
    elements with their units in order, and the work-array sizes."""
    lines = [f"/* {lib}.h -- generated by damper_casadi {__version__} (CasADi {ca.CasadiMeta.version()}).",
             " *",
             " * Every function: int f(const casadi_real** arg, casadi_real** res, casadi_int* iw,",
             " * casadi_real* w, int mem); arguments dense, column-major, SI units. Per function:", " *"]
    for e in exported:
        f = e.function
        w_bytes = 8 * int(f.sz_w()) + 8 * int(f.sz_iw())
        lines.append(f" * {e.name}: {e.description}")
        for kind, ports in (("arg", e.inputs), ("res", e.outputs)):
            for i, pt in enumerate(ports):
                els = ""
                if pt.elements:
                    pairs = [f"{n} [{u}]" if u else n for n, u in zip(pt.elements, pt.units or ("",) * len(pt.elements))]
                    els = ": " + ", ".join(pairs)
                lines.append(f" *   {kind}[{i}] {pt.name} ({pt.rows}x{pt.cols}) {pt.description}{els}")
        note = f" -- more than {STACK_BYTES // 1024} KiB: allocate on the heap" if w_bytes > STACK_BYTES else ""
        lines.append(f" *   work: {e.name}_work gives sz_w = {int(f.sz_w())} doubles, sz_iw = {int(f.sz_iw())} "
                     f"integers ({w_bytes} bytes){note}")
        lines.append(" *")
    lines.append(" */")
    return "\n".join(lines) + "\n"


def shared_library_name(lib: str, platform: str | None = None) -> str:
    """The shared library's file name on ``platform`` (default: this one): ``lib<lib>.so``
    on Linux, ``lib<lib>.dylib`` on macOS, ``<lib>.dll`` on Windows."""
    import sys

    plat = sys.platform if platform is None else platform
    if plat == "darwin":
        return f"lib{lib}.dylib"
    if plat.startswith(("win", "cygwin", "msys")):
        return f"{lib}.dll"
    return f"lib{lib}.so"


def _makefile(lib: str) -> str:
    flags = " ".join(CFLAGS)
    return f"""# Rebuild the generated library and the example with the system C compiler (cc, clang or
# MinGW gcc; CC=... to choose): lib{lib}.so on Linux, lib{lib}.dylib on macOS, {lib}.dll on Windows.
CC ?= cc
CFLAGS ?= {flags}
ifeq ($(OS),Windows_NT)
  SHLIB = {lib}.dll
  SHFLAGS = -shared
  RPATH =
  EXE = example.exe
else ifeq ($(shell uname -s),Darwin)
  SHLIB = lib{lib}.dylib
  SHFLAGS = -dynamiclib
  RPATH = -Wl,-rpath,@loader_path
  EXE = example
else
  SHLIB = lib{lib}.so
  SHFLAGS = -fPIC -shared
  RPATH = -Wl,-rpath,'$$ORIGIN'
  EXE = example
endif

all: $(SHLIB) $(EXE)

$(SHLIB): {lib}.c {lib}.h
\t$(CC) $(CFLAGS) $(SHFLAGS) {lib}.c -o $@ -lm

$(EXE): example_main.c $(SHLIB)
\t$(CC) $(CFLAGS) example_main.c -L. -l{lib} $(RPATH) -lm -o $@

clean:
\trm -f $(SHLIB) $(EXE)
"""


def _random_inputs(port, base: dict, rng) -> np.ndarray:
    """Realistic random values for a port: about the example's operating point."""
    n = port.name
    if n in base:
        b = np.asarray(base[n], dtype=float).reshape((port.rows, port.cols), order="F")
        if n in ("x", "x0"):
            return b + 1e-3 * rng.standard_normal(b.shape)
        if n in ("p", "theta"):
            return b * (1.0 + 0.05 * rng.uniform(-1, 1, b.shape))
        if n in ("u", "u_last"):
            return b + np.array([1e-3 if u == "m" else 1.0 for u in port.units])[:, None] * \
                rng.standard_normal(b.shape)
        return b
    if n == "v":
        return 0.3 * rng.standard_normal((port.rows, port.cols))
    raise CodegenError(f"no test values for input '{n}'")


def check_library(lib_path: Path, exported: list, base: dict, seed: int = 0) -> dict:
    """Evaluate every function of the library through ``casadi.external`` and through
    ``ctypes`` on random inputs and compare with the in-process CasADi evaluation."""
    from damper_casadi.compiled.clib import CLibrary

    rng = np.random.default_rng(seed)
    clib = CLibrary(lib_path)
    report = {}
    for e in exported:
        ins = [_random_inputs(p, base, rng) for p in e.inputs]
        ref = [np.array(v) for v in e.function.call([ca.DM(a) for a in ins])]
        ext = ca.external(e.name, str(lib_path))
        via_ext = [np.array(v) for v in ext.call([ca.DM(a) for a in ins])]
        via_c = clib.function(e.name)(*ins)

        def rel(outs):
            worst = 0.0
            for a, b in zip(outs, ref):
                scale = max(float(np.max(np.abs(b))) if b.size else 0.0, 1e-300)
                worst = max(worst, float(np.max(np.abs(np.asarray(a).reshape(b.shape) - b))) / scale
                            if b.size else 0.0)
            return worst

        r_ext, r_c = rel(via_ext), rel(via_c)
        finite = all(np.all(np.isfinite(b)) for b in ref)
        report[e.name] = {"external_rel_err": r_ext, "ctypes_rel_err": r_c,
                          "pass": bool(finite and r_ext <= CHECK_RTOL and r_c <= CHECK_RTOL)}
    return report


def export_c(model, out: str | Path, params=None, problem=None, lap_file=None, options=None,
             fitted=None, check: bool = False, quick: bool = False, progress=None, inputs=None,
             integrator: str | None = None, target: str = "library", sets: dict | None = None) -> dict:
    """Export a model (and a problem's objective) as C into ``out``; see the module docstring.

    The step is checked at the exported values first (RK4's stability, an implicit step's
    accuracy): an export that would diverge is refused with the fix named.

    Parameters
    ----------
    model : str, Path or Model
        A bundled model's name, a model file's path, or a :class:`~damper_casadi.catalog.Model`
        (e.g. from ``Model.from_topology``); may be None with ``fitted`` or ``problem``.
    out : str or Path
        The export folder (written whole, or not at all).
    params : str or Path, optional
        The parameter set (default: the problem's, else ``unm_fsae_2007``).
    problem : str, Path or FitProblem, optional
        A problem of that model: its objective is exported too.
    lap_file : str or Path, optional
        The lap of the example inputs and of the check.
    options : dict, optional
        The model's options (``damper="knee"``, ...).
    fitted : str or Path, optional
        A result file: fixes the parameters to the fit's and, where the result records its
        provenance, rebuilds the fit's car (model, set, options, integrator, lap).
    check : bool
        Compile, call every function against CasADi, and compare the exported ``simulate``
        with an independent CVODES reference.
    quick : bool
        Size the whole-lap simulation (and the objective) for the short lap of ``run --quick``.
    progress : callable, optional
    inputs : dict, optional
        Maps the model's inputs that do not follow the naming convention (without a problem).
    integrator : str, optional
        The exported simulation's step (default: the fit's or problem's, else RK4).
    target : {"library", "mex", "sfunction"}
        Besides the C library: a MATLAB MEX gateway with ``build.m`` and ``example.m``, or
        Simulink S-functions of the per-step functions with ``build.m``
        (:mod:`damper_casadi.codegen.matlab`); both with ``example_inputs.mat``.
    sets : dict, optional
        Parameter values over the set's (the command line's ``--set``: name -> a string with its
        unit), for a model or a problem of it.

    Returns
    -------
    dict
        The export's summary (the manifest, plus the check report with ``check``).
    """
    say = progress or (lambda m: None)
    if target not in EXPORT_TARGETS:
        raise CodegenError(f"export target {target!r}; allowed: {', '.join(EXPORT_TARGETS)}")
    out = _out_folder(out)
    cc = compiler()
    t0 = time.perf_counter()
    model, prob, lap, roads, fixed, car, scenarios = _setup(model, params, problem, lap_file, options, fitted, quick,
                                                            inputs, sets)
    inputs = car.inputs if car is not None else inputs
    steps = lap.n - 1
    integrator, newton, vals = _checked_step(model, car, fixed, integrator, lap, roads, inputs, say)
    say(f"{model.name}: functions for {steps} steps of {lap.dt * 1000:.3g} ms ({lap.name}), {integrator}")
    lib = f"damper_{_c_name(model.name)}"
    exported = model_functions(model, steps, fixed, integrator, newton, prefix=f"{lib}_")
    if scenarios:  # each scenario's objective and gradient, named by the scenario
        for name, sp in scenarios:
            exported += problem_functions(sp, prefix=f"{lib}_{name}_")
    elif prob is not None:
        exported += problem_functions(prob, prefix=f"{lib}_")
    cached_lib, hit = _compiled_library(exported, lib, cc, say)

    base = _call_values(model, car, prob, fixed, vals, lap, roads, inputs)
    x0, p = base["x0"], base["p"]

    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        shlib = _write_library_and_example(tmp, cached_lib, lib, exported, model, steps, fixed, integrator, base,
                                           lap.dt, prob)
        manifest = _write_target(tmp, target, lib, exported, model, base, say, vals=vals, integrator=integrator,
                                 newton=newton, lap=lap, manifest_of=lambda files: _manifest(
                                     model, fitted=fitted, fixed=fixed, prob=prob, integrator=integrator,
                                     newton=newton, lib=lib, p=p, lap=lap, steps=steps, shlib=shlib, target=target,
                                     matlab_files=files, cc=cc, hit=hit, exported=exported))
        summary = dict(manifest)
        if check:
            summary["check"] = _check_export(tmp, shlib, lib, exported, base, model, lap, roads, vals, x0, inputs,
                                             integrator, say)
        _remove_stale_export(out, {f.name for f in tmp.iterdir()})
        place_staged(tmp, out, "export", CodegenError)
        if tmp.exists():
            tmp.rmdir()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary["out"] = str(out)
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def _compiled_library(exported, lib: str, cc: str, say):
    """The exported functions as one shared library from the build cache (compiled there
    where missing): ``(its path, whether the cache had it)``."""
    import ctypes

    say(f"generating and compiling {len(exported)} functions ({cc} {' '.join(CFLAGS)})")
    t1 = time.perf_counter()
    _, cached_lib, hit = open_library([e.function for e in exported], lib, lambda path: ctypes.CDLL(str(path)))
    say(f"library {'from the build cache' if hit else 'compiled'} in {time.perf_counter() - t1:.1f} s")
    return cached_lib, hit


def _write_target(tmp: Path, target: str, lib: str, exported, model, base, say, *, vals, integrator, newton, lap,
                  manifest_of) -> dict:
    """``--target``'s files beside the library (MATLAB's, or the FMU) and ``manifest.json``
    (``manifest_of(matlab files)``); returns the manifest."""
    matlab_files = _write_matlab(tmp, target, lib, exported, model, say) if target != "fmu" else []
    manifest = manifest_of(matlab_files)
    if target == "fmu":
        from damper_casadi.codegen.fmu import write_fmu
        from damper_casadi.simulate import initial_state

        manifest["fmu"] = write_fmu(tmp, lib, model, vals, integrator, newton, initial_state(model, vals), lap, say)
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    if target in ("mex", "sfunction"):
        matlab.write_inputs_mat(tmp / "example_inputs.mat", exported, base, manifest)
    return manifest


def _write_matlab(tmp: Path, target: str, lib: str, exported, model, say) -> list:
    """``--target mex`` / ``sfunction``: CasADi's MEX gateway or the S-functions with
    ``build.m`` in the staging folder; the files' names (none for the plain library)."""
    if target == "library":
        return []
    say(f"writing the {'MEX gateway' if target == 'mex' else 'Simulink S-functions'} (CasADi's "
        f"generator), build.m and example_inputs.mat")
    files = (matlab.write_mex if target == "mex" else matlab.write_sfunctions)(tmp, lib, exported, model)
    return [*files, "example_inputs.mat"]


def _write_library_and_example(tmp: Path, cached_lib: Path, lib: str, exported, model, steps, fixed, integrator, base,
                               h: float, prob) -> str:
    """The library (sources, header, shared object) copied into the staging folder ``tmp``,
    with the example program (built), its inputs and a Makefile; returns the shared object's name."""
    os.chmod(tmp, 0o755)
    shutil.copyfile(cached_lib.with_suffix(".c"), tmp / f"{lib}.c")
    (tmp / f"{lib}.h").write_text(header_comment(lib, exported) + cached_lib.with_suffix(".h").read_text())
    shlib = shared_library_name(lib)
    shutil.copyfile(cached_lib, tmp / shlib)
    (tmp / "example_main.c").write_text(_example_source(lib, model, steps, fixed is not None, integrator))
    _write_example_inputs(tmp / "example_inputs.txt", model, base["x0"], base["p"], h, base["U"], fixed is not None,
                          u_last=base["u_last"], theta=base.get("theta"),
                          theta_names=[f.name for f in prob.free] if prob is not None else ())
    (tmp / "Makefile").write_text(_makefile(lib))
    compile_files([tmp / "example_main.c"], tmp / "example", shared=False,
                  libs=(f"-L{tmp}", f"-l{lib}", "-Wl,-rpath,@loader_path" if shlib.endswith(".dylib")
                        else "-Wl,-rpath,$ORIGIN"))
    return shlib


def _out_folder(out) -> Path:
    """The export folder, absolute; refused where it is a file or its parent is missing."""
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise CodegenError(f"--out '{out}' exists and is not a directory")
    if not out.parent.exists():
        raise CodegenError(f"the folder of --out '{out}' ('{out.parent}') does not exist")
    return out


def _checked_step(model, car, fixed, integrator, lap, roads, inputs, say):
    """The exported step (the fit's or problem's integrator unless given, else RK4), checked at
    the exported values: ``(integrator, newton iterations, values)``; refused (with the fix) where
    the exported whole-lap simulation would diverge."""
    from damper_casadi.emit.integrators import INTEGRATORS
    from damper_casadi.fit.problem import check_step_at

    if integrator is None:
        integrator = car.integrator if car is not None else "rk4"
    if integrator not in INTEGRATORS:
        raise CodegenError(f"integrator {integrator!r}; allowed: {', '.join(INTEGRATORS)}")
    newton = car.newton_iterations if car is not None else 3
    how = car.initial_state if car is not None else "rest"
    vals = dict(fixed) if fixed is not None else dict(car.base_values() if car else model.values)
    say(f"checking the {integrator} step of {lap.dt * 1000:.3g} ms at the exported values")
    check_step_at(model, vals, integrator, lap, roads, inputs=inputs, newton=newton, initial_state=how,
                  what=f"export of model '{model.name}'", where="at the exported parameter values",
                  rk4_fix="export the L-stable step instead (--integrator radau2, what the bundled fits use), "
                          "or drive it with a lap of dt <= {dt}")
    return integrator, newton, vals


def _call_values(model, car, prob, fixed, vals, lap, roads, inputs) -> dict:
    """The exported functions' example inputs: the start state ``x0``, parameters ``p``, step
    ``h``, the lap's inputs ``U`` (one column per step), the first and last inputs and, with a
    problem, ``theta`` (its free parameters at its start, or the fitted values)."""
    from damper_casadi.simulate import drive_inputs, initial_state

    # (a problem whose objective weights a signal starts its filters inside: the car's own start)
    x0 = car.dynamics.car_state(car.start_state(vals)) if car is not None else initial_state(model, vals)
    Uall = drive_inputs(model, lap, roads, inputs)
    base = {"x": x0, "x0": x0, "p": export_parameter_vector(model, vals), "h": np.array([lap.dt]),
            "U": Uall[:-1].T, "u": Uall[0], "u_last": Uall[-1]}
    if prob is not None:
        start = {**prob.start_values(), **(fixed or {})}
        base["theta"] = np.array([start[f.name] for f in prob.free])
    return base


def _manifest(model, *, fitted, fixed, prob, integrator, newton, lib, p, lap, steps, shlib, target, matlab_files, cc,
              hit, exported) -> dict:
    """The export's ``manifest.json``: what was exported, in which order and units, how it was
    built and how to call it."""
    from damper_casadi.catalog import model_names

    dyn = model.dynamics
    return {
        "generator": f"damper_casadi {__version__}",
        "casadi": ca.CasadiMeta.version(),
        "model": model.name,
        "options": dict(model.options),
        "parameter_set": model.parameters.name,
        "convention": model.parameters.convention,
        "parameters_fixed": fixed is not None,
        "fitted_result": str(fitted) if fitted is not None else None,
        "problem": prob.name if prob is not None else None,
        "integrator": integrator,
        "newton_iterations": newton if integrator != "rk4" else None,
        "symbol_prefix": f"{lib}_",
        "state_order": [{"name": n, "unit": u} for n, u in zip(dyn.state_names, state_units(model))],
        "input_order": [{"name": n, "unit": u} for n, u in zip(dyn.input_names, input_units(model))],
        "parameter_order": [{"name": n, "unit": u, "value": float(v), "kind": model.specs[n].kind,
                             "description": model.specs[n].description}
                            for n, u, v in zip(parameter_order(model), parameter_units(model), p)],
        "model_source": str(model.source.path) if model.source.path else (
            "bundled" if model.source.bundled and model.name in model_names() else "Model.from_topology"),
        "output_order": [{"name": n, "unit": u} for n, u in zip(dyn.output_names, dyn.output_units)],
        "lap": {"name": lap.name, "dt_s": lap.dt, "steps": steps},
        "library": shlib,
        "target": target,
        **({"matlab": {"files": matlab_files, "build": "build.m",
                       **({"example": "example.m", "gateway": f"{lib}_mex"} if target == "mex" else
                          {"sfunctions": [f[:-2] for f in matlab_files if f.startswith("sfun_")
                                          and f != f"sfun_{lib}_car.c"],
                           "car_block": {"sfunction": f"sfun_{lib}_car", "example": "car_example.m",
                                         "dialog_parameters": ["p", "x0"], "states": "continuous"}})}}
           if target in ("mex", "sfunction") else {}),
        "header": f"{lib}.h",
        "sources": [f"{lib}.c"],
        "build": {"compiler": cc, "flags": list(CFLAGS + SHARED_FLAGS),
                  "command": f"cc {' '.join(CFLAGS + SHARED_FLAGS)} {lib}.c -o {shlib} -lm",
                  "cache_hit": hit},
        "example": {"source": "example_main.c", "inputs": "example_inputs.txt", "binary": "example",
                    "run": "./example example_inputs.txt"},
        "c_api": "CasADi's generated C API: int f(const double** arg, double** res, long long* iw, "
                 "double* w, int mem), with f_work, f_checkout/f_release, f_sparsity_in/out; "
                 "matrices column-major, all inputs and outputs dense",
        "functions": [e.to_dict() for e in exported],
    }


def _check_export(tmp: Path, shlib, lib, exported, base, model, lap, roads, vals, x0, inputs, integrator, say) -> dict:
    """``--check``: every function through ``casadi.external`` and ctypes against CasADi, the
    example program's final state against the library's, and the exported simulation against
    an independent CVODES reference; written to ``check.json``."""
    say("checking every function through casadi.external and ctypes against CasADi")
    rep = check_library(tmp / shlib, exported, base)
    run = subprocess.run([str(tmp / "example"), str(tmp / "example_inputs.txt")], capture_output=True,
                         text=True, cwd=tmp)
    final = _example_final_state(run.stdout)
    sim = [e for e in exported if e.name == f"{lib}_simulate"][0]
    X_all = np.array(sim.function.call([ca.DM(base[pt.name]) for pt in sim.inputs])[0])
    ref = X_all[:, -1]
    ok = run.returncode == 0 and final is not None and \
        float(np.max(np.abs(final - ref))) <= CHECK_RTOL * max(float(np.max(np.abs(ref))), 1e-300)
    rep["example_main"] = {"returncode": run.returncode, "pass": bool(ok),
                           "max_abs_err": float(np.max(np.abs(final - ref))) if final is not None else None}
    say(f"checking the exported simulation against CVODES (rtol 1e-10) over the first "
        f"{min(REFERENCE_SECONDS, lap.duration):g} s, and its whole lap for finite states")
    rep["reference"] = reference_check(model, lap, roads, vals, x0, X_all, inputs, integrator)
    (tmp / "check.json").write_text(json.dumps(rep, indent=2) + "\n")
    return rep


def reference_check(model, lap, roads, values: dict, x0, X, inputs, integrator: str) -> dict:
    """The exported whole-lap simulation's states ``X`` (nx x steps) against an independent
    reference: finite over the whole lap, and within :data:`REFERENCE_RTOL` of CVODES (rtol
    1e-10) over the first :data:`REFERENCE_SECONDS` (each state's RMS difference over that
    state's RMS)."""
    from damper_casadi.errors import DamperCasadiError
    from damper_casadi.simulate import simulate

    finite = bool(np.all(np.isfinite(X)))
    first_bad = None
    if not finite:
        k = int(np.nonzero(~np.all(np.isfinite(X), axis=0))[0][0])
        first_bad = float(lap.t[k + 1])
    n = min(int(round(REFERENCE_SECONDS / lap.dt)) + 1, lap.n)
    win = lap.window(0.0, lap.t[n - 1])
    try:
        cv = simulate(model, win, None if roads is None else roads.head(n), values, method="cvodes", x0=x0,
                      inputs=inputs).x[1:].T  # the states after each step, as X
    except DamperCasadiError as e:
        return {"finite": finite, "pass": False, "error": str(e), "integrator": integrator}
    ours = X[:, : cv.shape[1]]
    scale = np.maximum(np.linalg.norm(cv, axis=1), 1e-12)
    err = np.linalg.norm(ours - cv, axis=1) / scale if finite else np.full(cv.shape[0], np.inf)
    worst = int(np.argmax(err))
    rel = float(err[worst])
    return {"finite": finite, "first_non_finite_t_s": first_bad, "window_s": float(win.duration),
            "integrator": integrator, "reference": "cvodes rtol 1e-10", "max_rel_err": rel,
            "worst_state": model.dynamics.state_names[worst], "rtol": REFERENCE_RTOL,
            "pass": bool(finite and rel <= REFERENCE_RTOL)}


def _example_final_state(stdout: str) -> np.ndarray | None:
    vals = []
    for line in stdout.splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 2:
            try:
                vals.append(float(parts[1]))
            except ValueError:
                return None
    return np.array(vals) if vals else None



def _remove_stale_export(out: Path, writing: set) -> None:
    """An earlier export's files in ``out`` that this one does not write (another model's
    sources, library and check report would otherwise stay beside the new manifest)."""
    man = out / "manifest.json"
    if not man.is_file():
        return
    try:
        old = json.loads(man.read_text())
    except (OSError, ValueError):
        return
    if not isinstance(old, dict) or not str(old.get("generator", "")).startswith("damper_casadi"):
        return  # not ours: leave the folder alone (place_staged still replaces what we write)
    names = {old.get("library"), old.get("header"), *(old.get("sources") or [])}
    ex = old.get("example") or {}
    names |= {ex.get("source"), ex.get("inputs"), ex.get("binary"), "Makefile", "check_report.json", "check.json"}
    names |= set((old.get("matlab") or {}).get("files") or [])
    for n in names:
        if isinstance(n, str) and n and "/" not in n and n not in writing and (out / n).is_file():
            (out / n).unlink()
