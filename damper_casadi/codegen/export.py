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

from damper_casadi import __version__
from damper_casadi.codegen.build import CFLAGS, SHARED_FLAGS, compile_files, compiler, open_library
from damper_casadi.codegen.functions import (
    input_units, model_functions, parameter_units, problem_functions, state_units,
)
from damper_casadi.errors import CodegenError
from damper_casadi.textfile import place_staged, read_json

CHECK_RTOL = 1e-12


def _fitted_values(path: Path, model) -> dict:
    """Parameter values from a fit's JSON (``solve --out``): its ``fixed`` and ``params``."""
    d = read_json(path, "fitted-result file", CodegenError)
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


def _setup(model_ref, params, problem, lap_file, options, fitted, quick, inputs=None):
    """The model, the problem (or None), the lap and roads of the simulation, fixed values."""
    from damper_casadi.catalog import DEFAULT_PARAMS, Model, resolve_model
    from damper_casadi.nlp.problem import FitProblem
    from damper_casadi.nlp.problems import build_problem, load_problem_spec, make_lap, make_roads

    prob = None
    if isinstance(problem, FitProblem):
        if isinstance(model_ref, Model) and problem.model is not model_ref:
            raise CodegenError(f"problem '{problem.name}' is a fit of another Model object than the one given")
        prob = problem
        model = prob.model
        lap, roads = prob.fit_inputs()
    elif problem is not None:
        spec = load_problem_spec(problem)
        mine = model_ref.source.ref if isinstance(model_ref, Model) else resolve_model(model_ref).ref
        if spec.model != mine:
            raise CodegenError(f"problem '{spec.name}' is a fit of model '{spec.model}', not '{mine}'")
        if params is not None and str(params) != spec.params:
            raise CodegenError(f"--params {params} conflicts with problem '{spec.name}', whose parameter set is "
                               f"'{spec.params}' (leave --params out)")
        if options:
            raise CodegenError("model options come from the problem file when --problem is given")
        prob = build_problem(spec, lap_file=lap_file, quick=quick)
        model = prob.model
        lap, roads = prob.fit_inputs()
    else:
        if isinstance(model_ref, Model):
            if params is not None or options:
                raise CodegenError("params and options come with the Model object; give them to Model.load instead")
            model = model_ref
        else:
            model = Model.load(model_ref, params=params or DEFAULT_PARAMS, **(options or {}))
        lap = make_lap("default", 0.005, lap_file, quick=quick)
        roads = make_roads({}, lap, model, inputs)
    fixed = None
    if fitted is not None:
        fixed = dict(model.values)
        if prob is not None:
            fixed.update(prob.base_values())
        fixed.update(_fitted_values(Path(fitted), model))
    return model, prob, lap, roads, fixed


def _example_source(lib: str, model, steps: int, fixed: bool) -> str:
    dyn = model.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    names = ", ".join(f'"{n}"' for n in dyn.state_names)
    units = ", ".join(f'"{u}"' for u in state_units(model))
    p_decl = "" if fixed else f"  double p[{npar}];\n"
    p_read = "" if fixed else "  if (read_values(f, p, NP) != 0) return fail(path, \"p\");\n"
    args = "x0, U, p, &h" if not fixed else "x0, U, &h"
    return f"""/* Generated by damper_casadi {__version__}: a whole-lap RK4 simulation of model '{model.name}'
 * ({steps} steps) through the generated function `simulate` of {lib}.h.
 *
 * Reads, from example_inputs.txt (or the file named on the command line), after any
 * leading '#' comment lines: x0 ({nx} values), {'' if fixed else f'p ({npar} values), '}h (1 value),
 * then U ({nu} values per step, one step per line, {steps} lines). Prints the final state.
 *
 *   cc -O2 example_main.c -L. -l{lib} -Wl,-rpath,'$ORIGIN' -lm -o example && ./example
 */
#include <stdio.h>
#include <stdlib.h>
#include "{lib}.h"

#define NX {nx}
#define NU {nu}
#define NP {npar}
#define NY {len(dyn.output_names)}
#define NSTEPS {steps}L

static const char *state_names[NX] = {{{names}}};
static const char *state_units[NX] = {{{units}}};

static int read_values(FILE *f, double *v, long n) {{
  long i;
  for (i = 0; i < n; ++i) {{
    if (fscanf(f, " %lf", &v[i]) != 1) return -1;
  }}
  return 0;
}}

static int fail(const char *path, const char *what) {{
  fprintf(stderr, "example: %s: cannot read %s (see the comment at the top of example_main.c)\\n", path, what);
  return 2;
}}

int main(int argc, char **argv) {{
  const char *path = argc > 1 ? argv[1] : "example_inputs.txt";
  FILE *f = fopen(path, "r");
  double x0[NX], h;
{p_decl}  double *U, *X, *Y, *w;
  const double **arg;
  double **res;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, *iw;
  int c, mem, flag;
  long i;
  if (f == NULL) {{
    fprintf(stderr, "example: cannot open %s\\n", path);
    return 2;
  }}
  while ((c = fgetc(f)) == '#') {{
    while ((c = fgetc(f)) != '\\n' && c != EOF) {{}}
  }}
  if (c != EOF) ungetc(c, f);
  U = malloc(sizeof(double) * NU * NSTEPS);
  X = malloc(sizeof(double) * NX * NSTEPS);
  Y = malloc(sizeof(double) * NY * NSTEPS);
  if (U == NULL || X == NULL || Y == NULL) {{
    fprintf(stderr, "example: out of memory\\n");
    return 1;
  }}
  if (read_values(f, x0, NX) != 0) return fail(path, "x0");
{p_read}  if (read_values(f, &h, 1) != 0) return fail(path, "h");
  if (read_values(f, U, NU * NSTEPS) != 0) return fail(path, "U");
  fclose(f);

  if (simulate_work(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0) return 1;
  arg = malloc(sizeof(*arg) * (size_t)sz_arg);
  res = malloc(sizeof(*res) * (size_t)sz_res);
  iw = malloc(sizeof(casadi_int) * (size_t)(sz_iw > 0 ? sz_iw : 1));
  w = malloc(sizeof(double) * (size_t)(sz_w > 0 ? sz_w : 1));
  {{
    const double *inputs[] = {{{args}}};
    for (i = 0; i < (long)(sizeof(inputs) / sizeof(inputs[0])); ++i) arg[i] = inputs[i];
  }}
  res[0] = X;
  res[1] = Y;
  simulate_incref();
  mem = simulate_checkout();
  flag = simulate(arg, res, iw, w, mem);
  simulate_release(mem);
  simulate_decref();
  if (flag != 0) {{
    fprintf(stderr, "example: simulate returned %d\\n", flag);
    return 1;
  }}
  printf("final state after %ld steps of %g s:\\n", NSTEPS, h);
  for (i = 0; i < NX; ++i) printf("%-12s % .17g %s\\n", state_names[i], X[NX * (NSTEPS - 1) + i], state_units[i]);
  free(U); free(X); free(Y); free(w); free(iw); free(arg); free(res);
  return 0;
}}
"""


def _write_example_inputs(path: Path, model, x0, p, h, U, fixed: bool) -> None:
    dyn = model.dynamics
    lines = [f"# damper_casadi example inputs for model '{model.name}'",
             f"# x0 ({dyn.nx}): {' '.join(dyn.state_names)}"]
    if not fixed:
        lines.append(f"# p ({len(p)}): {' '.join(dyn.param_names)}")
    lines += ["# h [s]", f"# U: {U.shape[1]} lines of {' '.join(dyn.input_names)}"]
    body = [" ".join(f"{v:.17g}" for v in x0)]
    if not fixed:
        body.append(" ".join(f"{v:.17g}" for v in p))
    body.append(f"{h:.17g}")
    body += [" ".join(f"{v:.17g}" for v in col) for col in U.T]
    path.write_text("\n".join(lines + body) + "\n")


def _makefile(lib: str) -> str:
    flags = " ".join(CFLAGS)
    return f"""# Rebuild the generated library and the example with the system C compiler.
CC ?= cc
CFLAGS ?= {flags}

all: lib{lib}.so example

lib{lib}.so: {lib}.c {lib}.h
\t$(CC) $(CFLAGS) -fPIC -shared {lib}.c -o $@ -lm

example: example_main.c lib{lib}.so
\t$(CC) $(CFLAGS) example_main.c -L. -l{lib} -Wl,-rpath,'$$ORIGIN' -lm -o $@

clean:
\trm -f lib{lib}.so example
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
    from damper_casadi.codegen.clib import CLibrary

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
             fitted=None, check: bool = False, quick: bool = False, progress=None, inputs=None) -> dict:
    """Export a model (and a problem's objective) as C into ``out``; see the module docstring.

    ``model`` is a bundled model's name, a model file's path, or a
    :class:`~damper_casadi.catalog.Model` (e.g. from ``Model.from_topology``); ``problem`` a
    problem name or file, or a :class:`~damper_casadi.nlp.problem.FitProblem` of that model.
    ``quick`` sizes the whole-lap simulation (and a problem's objective) for the short lap
    of ``run --quick`` (1 s) instead of the built-in lap. ``inputs`` maps the model's inputs
    that do not follow the naming convention for the example's lap (without a problem).

    Returns the export's summary (the manifest plus the check report when ``check``).
    """
    say = progress or (lambda m: None)
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise CodegenError(f"--out '{out}' exists and is not a directory")
    if not out.parent.exists():
        raise CodegenError(f"the folder of --out '{out}' ('{out.parent}') does not exist")
    cc = compiler()
    t0 = time.perf_counter()
    model, prob, lap, roads, fixed = _setup(model, params, problem, lap_file, options, fitted, quick, inputs)
    inputs = prob.inputs if prob is not None else inputs
    from damper_casadi.catalog import model_names
    from damper_casadi.simulate import drive_inputs, initial_state

    steps = lap.n - 1
    say(f"{model.name}: functions for {steps} steps of {lap.dt * 1000:.3g} ms ({lap.name})")
    integrator = prob.integrator if prob is not None else "rk4"
    exported = model_functions(model, steps, fixed, integrator, prob.newton_iterations if prob is not None else 3)
    if prob is not None:
        exported += problem_functions(prob)
    lib = f"damper_{model.name}"
    say(f"generating and compiling {len(exported)} functions ({cc} {' '.join(CFLAGS)})")
    t1 = time.perf_counter()
    import ctypes

    _, cached_lib, hit = open_library([e.function for e in exported], lib, lambda path: ctypes.CDLL(str(path)))
    t_build = time.perf_counter() - t1
    say(f"library {'from the build cache' if hit else 'compiled'} in {t_build:.1f} s")

    vals = dict(fixed) if fixed is not None else dict(prob.base_values() if prob else model.values)
    x0 = prob.start_state(vals) if prob is not None else initial_state(model, vals)
    p = model.dynamics.parameter_vector(vals)
    U = drive_inputs(model, lap, roads, inputs)[:-1].T
    base = {"x": x0, "x0": x0, "p": p, "h": np.array([lap.dt]), "U": U,
            "u": np.zeros(len(model.dynamics.input_names)), "u_last": np.zeros(len(model.dynamics.input_names))}
    if prob is not None:  # the free parameters at the problem's start (or the fitted values)
        start = {**prob.start_values(), **(fixed or {})}
        base["theta"] = np.array([start[f.name] for f in prob.free])

    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        os.chmod(tmp, 0o755)
        shutil.copyfile(cached_lib.with_suffix(".c"), tmp / f"{lib}.c")
        shutil.copyfile(cached_lib.with_suffix(".h"), tmp / f"{lib}.h")
        shutil.copyfile(cached_lib, tmp / f"lib{lib}.so")
        (tmp / "example_main.c").write_text(_example_source(lib, model, steps, fixed is not None))
        _write_example_inputs(tmp / "example_inputs.txt", model, x0, p, lap.dt, U, fixed is not None)
        (tmp / "Makefile").write_text(_makefile(lib))
        compile_files([tmp / "example_main.c"], tmp / "example", shared=False,
                      libs=(f"-L{tmp}", f"-l{lib}", "-Wl,-rpath,$ORIGIN"))
        dyn = model.dynamics
        manifest = {
            "generator": f"damper_casadi {__version__}",
            "casadi": ca.__version__,
            "model": model.name,
            "options": dict(model.options),
            "parameter_set": model.parameters.name,
            "convention": model.parameters.convention,
            "parameters_fixed": fixed is not None,
            "fitted_result": str(fitted) if fitted is not None else None,
            "problem": prob.name if prob is not None else None,
            "state_order": [{"name": n, "unit": u} for n, u in zip(dyn.state_names, state_units(model))],
            "input_order": [{"name": n, "unit": u} for n, u in zip(dyn.input_names, input_units(model))],
            "parameter_order": [{"name": n, "unit": u, "value": float(v), "kind": model.specs[n].kind,
                                 "description": model.specs[n].description}
                                for n, u, v in zip(dyn.param_names, parameter_units(model), p)],
            "model_source": str(model.source.path) if model.source.path else (
                "bundled" if model.source.bundled and model.name in model_names() else "Model.from_topology"),
            "output_order": [{"name": n, "unit": u} for n, u in zip(dyn.output_names, dyn.output_units)],
            "lap": {"name": lap.name, "dt_s": lap.dt, "steps": steps},
            "library": f"lib{lib}.so",
            "header": f"{lib}.h",
            "sources": [f"{lib}.c"],
            "build": {"compiler": cc, "flags": list(CFLAGS + SHARED_FLAGS),
                      "command": f"cc {' '.join(CFLAGS + SHARED_FLAGS)} {lib}.c -o lib{lib}.so -lm",
                      "cache_hit": hit},
            "example": {"source": "example_main.c", "inputs": "example_inputs.txt", "binary": "example",
                        "run": "./example example_inputs.txt"},
            "c_api": "CasADi's generated C API: int f(const double** arg, double** res, long long* iw, "
                     "double* w, int mem), with f_work, f_checkout/f_release, f_sparsity_in/out; "
                     "matrices column-major, all inputs and outputs dense",
            "functions": [e.to_dict() for e in exported],
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
        summary = dict(manifest)
        if check:
            say("checking every function through casadi.external and ctypes against CasADi")
            rep = check_library(tmp / f"lib{lib}.so", exported, base)
            run = subprocess.run([str(tmp / "example"), str(tmp / "example_inputs.txt")], capture_output=True,
                                 text=True, cwd=tmp)
            final = _example_final_state(run.stdout)
            sim = [e for e in exported if e.name == "simulate"][0]
            ref = np.array(sim.function.call([ca.DM(base[pt.name]) for pt in sim.inputs])[0])[:, -1]
            ok = run.returncode == 0 and final is not None and \
                float(np.max(np.abs(final - ref))) <= CHECK_RTOL * max(float(np.max(np.abs(ref))), 1e-300)
            rep["example_main"] = {"returncode": run.returncode, "pass": bool(ok),
                                   "max_abs_err": float(np.max(np.abs(final - ref))) if final is not None else None}
            (tmp / "check.json").write_text(json.dumps(rep, indent=2) + "\n")
            summary["check"] = rep
        place_staged(tmp, out, "export", CodegenError)
        if tmp.exists():
            tmp.rmdir()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary["out"] = str(out)
    summary["wall_s"] = time.perf_counter() - t0
    return summary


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

