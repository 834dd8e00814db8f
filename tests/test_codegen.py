"""Generated C: round trips for every bundled model, the problem objective and gradient,
fixed (fitted) parameters, the build cache, AddressSanitizer, and bad input."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from damper_casadi.cli import main
from damper_casadi.codegen import export_c
from damper_casadi.compiled.build import build_library, compiler
from damper_casadi.compiled.clib import CLibrary

MODELS = {
    "quarter_car_2dof": {},
    "roll_2dof": {},
    "half_car_4dof": {},
    "full_car_7dof": {"damper": "knee"},
}


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for name, opts in MODELS.items():
        out[name] = export_c(name, root / name, options=opts, check=True, quick=True)
    return out


@pytest.mark.parametrize("name", list(MODELS))
def test_round_trip_every_function(exports, name):
    s = exports[name]
    names = [f["name"] for f in s["functions"]]
    pre = f"damper_{name}_"  # every C symbol carries the model's name: two cars link into one program
    assert names[:3] == [pre + "rhs", pre + "rk4_step", pre + "outputs"]
    assert pre + "simulate" in names and pre + "damper_force" in names
    for fn, r in s["check"].items():
        assert r["pass"], (fn, r)
    # each function was compared through both loaders, the simulation against CVODES too
    assert set(s["check"]) == set(names) | {"example_main", "reference"}
    assert s["check"]["reference"]["finite"] and s["check"]["reference"]["max_rel_err"] < 1e-2


@pytest.mark.parametrize("name", list(MODELS))
def test_standalone_example_matches_python_simulation(exports, name):
    from damper_casadi.catalog import Model
    from damper_casadi.fit.problem_file import make_lap, make_roads
    from damper_casadi.simulate import simulate

    out = Path(exports[name]["out"])
    # rebuild the example from the written sources alone, as a user would
    exe = out / "example_rebuilt"
    subprocess.run([compiler(), "-O2", "-Wall", "-Wextra", "-Werror", "example_main.c", f"damper_{name}.c",
                    "-o", str(exe), "-lm"], cwd=out, check=True, capture_output=True)
    r = subprocess.run([str(exe)], cwd=out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    final = np.array([float(line.split()[1]) for line in r.stdout.splitlines()[1:]])
    model = Model.load(name, **MODELS[name])
    lap = make_lap("default", 0.005, quick=True)
    traj = simulate(model, lap, make_roads({}, lap, model))
    ref = traj.x[-1]
    assert final.shape == ref.shape
    np.testing.assert_allclose(final, ref, rtol=1e-12, atol=1e-15)
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["name"] for s in manifest["state_order"]] == list(model.dynamics.state_names)
    assert manifest["lap"]["steps"] == lap.n - 1


def test_manifest_names_shapes_and_units(exports):
    m = json.loads((Path(exports["full_car_7dof"]["out"]) / "manifest.json").read_text())
    fns = {f["name"].removeprefix("damper_full_car_7dof_"): f for f in m["functions"]}
    rhs = fns["rhs"]
    assert [p["name"] for p in rhs["inputs"]] == ["x", "u", "p"]
    assert rhs["inputs"][0]["shape"] == [14, 1] and rhs["inputs"][0]["units"][:1] == ["m"]
    assert rhs["inputs"][0]["units"][5] == "rad" and rhs["inputs"][0]["units"][12] == "rad/s"
    units = dict(zip(rhs["inputs"][2]["elements"], rhs["inputs"][2]["units"]))
    assert units["c1f"] == "N*s/m" and units["kf"] == "N/m" and units["Mb"] == "kg"
    sim = fns["simulate"]
    assert sim["outputs"][0]["shape"] == [14, m["lap"]["steps"]]
    assert fns["damper_force"]["laws"] == {"damper_lf": "KneeDamperLaw", "damper_lr": "KneeDamperLaw",
                                           "damper_rr": "KneeDamperLaw", "damper_rf": "KneeDamperLaw"}
    assert "dW" in [o["name"] for o in m["output_order"]]


def test_damper_force_law_in_c_matches_closed_form(exports):
    """F = c2 v + (c1 - c2) vt tanh(v / vt) for the knee damper, evaluated in C."""
    out = Path(exports["full_car_7dof"]["out"])
    m = json.loads((out / "manifest.json").read_text())
    p = np.array([q["value"] for q in m["parameter_order"]])
    names = [q["name"] for q in m["parameter_order"]]
    v = np.array([-0.5, -0.02, 0.03, 0.4])
    f = CLibrary(out / m["library"]).function("damper_full_car_7dof_damper_force")(v, p)[0].ravel()
    val = dict(zip(names, p))
    for i, axle in enumerate("frrf"):  # dampers lf, lr, rr, rf
        c1, c2, vt = val[f"c1{axle}"], val[f"c2{axle}"], val[f"vt{axle}"]
        assert f[i] == pytest.approx(c2 * v[i] + (c1 - c2) * vt * np.tanh(v[i] / vt), rel=1e-14)


@pytest.mark.slow
def test_problem_objective_and_gradient_in_c(tmp_path):
    from damper_casadi.codegen.functions import problem_inputs
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    s = export_c("full_car_7dof", tmp_path / "p", problem="full7_knee4", check=True, quick=True)
    assert all(r["pass"] for r in s["check"].values()), s["check"]
    prob = build_problem(load_problem_spec("full7_knee4"), quick=True)
    inp = problem_inputs(prob)
    lib = CLibrary(tmp_path / "p" / s["library"])
    args = [inp[k] for k in ("theta", "U", "u_last", "x0")]
    J = lib.function("damper_full_car_7dof_objective")(*args)[0].item()
    assert J == pytest.approx(prob.objective(own_step=True), rel=1e-12)  # the NLP's step, exported
    J2, g = lib.function("damper_full_car_7dof_objective_gradient")(*args)
    assert J2.item() == pytest.approx(J, rel=1e-15)
    obj = lib.function("damper_full_car_7dof_objective")
    for k, th in enumerate(inp["theta"]):
        d = 1e-5 * th
        up, dn = inp["theta"].copy(), inp["theta"].copy()
        up[k] += d
        dn[k] -= d
        fd = (obj(up, *args[1:])[0].item() - obj(dn, *args[1:])[0].item()) / (2 * d)
        assert g.ravel()[k] == pytest.approx(fd, rel=1e-6, abs=1e-9 * abs(J) / th)


def test_two_exported_cars_link_into_one_program(exports, tmp_path):
    """Each export's symbols carry its model's name, so a program links the quarter car and
    the full car together and calls both right-hand sides (a clash would not link, or would
    silently call one car's function for both)."""
    from damper_casadi.catalog import Model
    from damper_casadi.codegen.functions import export_parameter_vector

    cars = ("quarter_car_2dof", "full_car_7dof")
    models = {n: Model.load(n, **MODELS[n]) for n in cars}
    calls, includes, libs = [], [], []
    for n in cars:
        out = Path(exports[n]["out"])
        includes.append(f'#include "{out}/damper_{n}.h"')
        libs += [f"-L{out}", f"-ldamper_{n}", f"-Wl,-rpath,{out}"]
        dyn = models[n].dynamics
        x = ", ".join(f"{0.001 * (i + 1):.17g}" for i in range(dyn.nx))
        u = ", ".join(f"{0.002 * (i + 1):.17g}" for i in range(len(dyn.input_names)))
        p = ", ".join(f"{v:.17g}" for v in export_parameter_vector(models[n], models[n].values))
        f = f"damper_{n}_rhs"
        calls.append(f"""  {{
    double x[] = {{{x}}}, u[] = {{{u}}}, p[] = {{{p}}}, xd[{dyn.nx}], w[4096];
    long long iw[256];
    const double *arg[8] = {{x, u, p}};
    double *res[4] = {{xd}};
    casadi_int a, r, i_, ww;
    int k;
    if ({f}_work(&a, &r, &i_, &ww) || ww > 4096 || i_ > 256 || {f}(arg, res, iw, w, 0)) return 1;
    for (k = 0; k < {dyn.nx}; ++k) printf("{n} %.17g\\n", xd[k]);
  }}""")
    src = "#include <stdio.h>\n" + "\n".join(includes) + "\nint main(void) {\n" + "\n".join(calls) + \
        "\n  return 0;\n}\n"
    (tmp_path / "both.c").write_text(src)
    r = subprocess.run([compiler(), "-Wall", "-Werror", "both.c", "-o", "both", *libs, "-lm"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = subprocess.run([str(tmp_path / "both")], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    for n in cars:
        got = np.array([float(ln.split()[1]) for ln in run.stdout.splitlines() if ln.split()[0] == n])
        dyn = models[n].dynamics
        x = 0.001 * np.arange(1, dyn.nx + 1)
        u = 0.002 * np.arange(1, len(dyn.input_names) + 1)
        ref = np.array(dyn.rhs(x, u, dyn.parameter_vector(models[n].values))).ravel()
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


def test_the_header_documents_every_argument_in_parameters_order(exports):
    out = Path(exports["full_car_7dof"]["out"])
    head = (out / "damper_full_car_7dof.h").read_text()
    m = json.loads((out / "manifest.json").read_text())
    order = [q["name"] for q in m["parameter_order"]]
    from damper_casadi.catalog import Model

    model = Model.load("full_car_7dof", damper="knee")
    declared = [n for n in model.source.parameters if n in model.dynamics.param_names]
    assert order[: len(declared)] == declared and order != sorted(order)  # the model file's order
    line = next(ln for ln in head.splitlines() if ln.startswith(" *   arg[2] p (") and "rhs" not in ln)
    assert line.index(f"{order[0]} [") < line.index(f"{order[1]} [")
    assert "damper_full_car_7dof_simulate_work gives sz_w" in head
    inputs = (out / "example_inputs.txt").read_text().splitlines()
    assert any(ln.startswith("# u_last") for ln in inputs)


def test_fitted_parameters_are_fixed_in_the_code(tmp_path):
    from damper_casadi.catalog import Model

    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"params": {"c1f": 2500.0, "c2f": 900.0, "c1r": 1800.0, "c2r": 700.0},
                               "fixed": {"vtf": 0.05, "vtr": 0.05}, "success": True}))
    s = export_c("full_car_7dof", tmp_path / "f", options={"damper": "knee"}, fitted=fit, quick=True, check=True)
    assert all(r["pass"] for r in s["check"].values())
    assert s["parameters_fixed"]
    fns = {f["name"].removeprefix("damper_full_car_7dof_"): f for f in s["functions"]}
    assert [p["name"] for p in fns["rhs"]["inputs"]] == ["x", "u"]
    model = Model.load("full_car_7dof", damper="knee")
    vals = dict(model.values, c1f=2500.0, c2f=900.0, c1r=1800.0, c2r=700.0, vtf=0.05, vtr=0.05)
    x = np.linspace(-0.01, 0.01, 14)
    u = np.array([0.001, 0.0, -0.001, 0.002, 5.0, 1.0, 0.0])
    ref = np.array(model.dynamics.rhs(x, u, model.dynamics.parameter_vector(vals))).ravel()
    got = CLibrary(tmp_path / "f" / s["library"]).function("damper_full_car_7dof_rhs")(x, u)[0].ravel()
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)


def test_build_cache_reuses_and_rekeys(tmp_path, monkeypatch):
    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x", 2)
    f = ca.Function("sq", [x], [x * x])
    lib1, hit1 = build_library([f], "t")
    lib2, hit2 = build_library([f], "t")
    g = ca.Function("sq", [x], [x * x * x])
    lib3, hit3 = build_library([g], "t")
    assert (hit1, hit2, hit3) == (False, True, False)
    assert lib1 == lib2 != lib3 and lib1.parent == tmp_path / "cache" / "build"
    assert float(ca.external("sq", str(lib3))(2.0)[0]) == 8.0
    assert not list((tmp_path / "cache" / "build").glob(".t_*")), "temporary build folders are cleaned up"


def test_the_optimisation_level_is_part_of_the_key_and_checked(tmp_path, monkeypatch):
    """DAMPER_CASADI_OPTIMIZE (the suite's 0, a user's default 2): each level its own library, the
    same numbers; a level that is none says which are."""
    from damper_casadi.errors import CodegenError

    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(tmp_path / "cache"))
    x = ca.SX.sym("x", 2)
    f = ca.Function("cube", [x], [ca.sin(x) * x * x])
    libs = {}
    for level in ("0", "2"):
        monkeypatch.setenv("DAMPER_CASADI_OPTIMIZE", level)
        libs[level], hit = build_library([f], "t")
        assert not hit
    assert libs["0"] != libs["2"]
    values = [float(ca.external("cube", str(lib))(0.7)[0]) for lib in libs.values()]
    assert values[0] == values[1] == pytest.approx(np.sin(0.7) * 0.49, rel=1e-15)
    monkeypatch.setenv("DAMPER_CASADI_OPTIMIZE", "3")
    with pytest.raises(CodegenError, match="DAMPER_CASADI_OPTIMIZE = '3': allowed 0, 1 or 2"):
        build_library([f], "t")


def test_processes_wanting_one_library_at_once_build_it_once(tmp_path):
    """Two processes (xdist workers, run's background builds) asking for the same library at
    the same moment: one compiles it, the other waits on its lock and loads that build."""
    import sys

    script = (
        "import sys, casadi as ca\n"
        "from damper_casadi.compiled.build import build_library\n"
        "x = ca.SX.sym('x', 40)\n"
        "f = ca.Function('big', [x], [ca.sin(x) * ca.cos(x * x) + ca.exp(x) * x[::-1]])\n"
        "lib, hit = build_library([f], 'lockt')\n"
        "print(int(hit), lib)\n"
    )
    env = {**os.environ, "DAMPER_CASADI_CACHE": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    hits = sorted(int(o.split()[0]) for o, _ in outs)
    assert hits == [0, 1]  # built once, loaded once
    assert len({o.split()[1] for o, _ in outs}) == 1
    assert len(list((tmp_path / "cache" / "build").glob("lockt_*.so"))) == 1


def test_generated_library_under_address_sanitizer(exports, tmp_path):
    """Every function of the 7DOF library called from C, built with ASan and UBSan."""
    out = Path(exports["full_car_7dof"]["out"])
    m = json.loads((out / "manifest.json").read_text())
    lib = "damper_full_car_7dof"
    calls = []
    for f in m["functions"]:
        n = f["name"]
        calls.append(f"  if (call({n}, {n}_work, {n}_n_in, {n}_n_out, {n}_sparsity_in, {n}_sparsity_out)) return 1;")
    harness = tmp_path / "harness.c"
    harness.write_text(f"""#include <stdio.h>
#include <stdlib.h>
#include "{lib}.h"
typedef int (*fn_t)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
typedef int (*work_t)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
typedef casadi_int (*n_t)(void);
typedef const casadi_int* (*sp_t)(casadi_int);
static casadi_int nnz(const casadi_int* sp) {{
  return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]];
}}
static int call(fn_t f, work_t work, n_t n_in, n_t n_out, sp_t sp_in, sp_t sp_out) {{
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k;
  const casadi_real **arg; casadi_real **res, *w; casadi_int *iw; int flag;
  if (work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  arg = calloc((size_t)sz_arg, sizeof(*arg)); res = calloc((size_t)sz_res, sizeof(*res));
  iw = malloc(sizeof(casadi_int) * (size_t)(sz_iw + 1)); w = malloc(sizeof(casadi_real) * (size_t)(sz_w + 1));
  for (i = 0; i < n_in(); ++i) {{
    casadi_real *a = malloc(sizeof(casadi_real) * (size_t)nnz(sp_in(i)));
    for (k = 0; k < nnz(sp_in(i)); ++k) a[k] = 1e-3 * (double)(k % 7 + 1);
    arg[i] = a;
  }}
  for (i = 0; i < n_out(); ++i) res[i] = malloc(sizeof(casadi_real) * (size_t)nnz(sp_out(i)));
  flag = f(arg, res, iw, w, 0);
  for (i = 0; i < n_in(); ++i) free((void*)arg[i]);
  for (i = 0; i < n_out(); ++i) free(res[i]);
  free(arg); free(res); free(iw); free(w);
  return flag;
}}
int main(void) {{
{chr(10).join(calls)}
  puts("all functions ran");
  return 0;
}}
""")
    exe = tmp_path / "harness"
    flags = ["-g", "-O1", "-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all"]
    subprocess.run([compiler(), *flags, "-I", str(out), str(harness), str(out / f"{lib}.c"), "-o", str(exe), "-lm"],
                   check=True, capture_output=True)
    r = subprocess.run([str(exe)], capture_output=True, text=True, env={"ASAN_OPTIONS": "detect_leaks=1"})
    assert r.returncode == 0 and "all functions ran" in r.stdout, r.stderr[-3000:]
    assert "AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr
    # and the standalone example too
    exe2 = tmp_path / "example_asan"
    subprocess.run([compiler(), *flags, str(out / "example_main.c"), str(out / f"{lib}.c"), "-o", str(exe2), "-lm"],
                   check=True, capture_output=True)
    r2 = subprocess.run([str(exe2), str(out / "example_inputs.txt")], capture_output=True, text=True)
    assert r2.returncode == 0 and "AddressSanitizer" not in r2.stderr, r2.stderr[-3000:]


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    return rc, *capsys.readouterr()


def test_cli_export_json_and_nothing_in_cwd(capsys, tmp_path):
    rc, out, err = _cli(capsys, "export-c", "quarter_car_2dof", "--quick", "--out", tmp_path / "q", "--check",
                        "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert Path(d["library"]).exists() and all(r["pass"] for r in d["check"].values())
    # the working directory (the test's private cwd, tmp_path) holds only what --out named
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q"]


@pytest.mark.parametrize("argv, message", [
    (["export-c", "nosuch", "--out", "o"], "unknown model 'nosuch'"),
    (["export-c", "quarter_car_2dof", "--out", "afile"], "exists and is not a directory"),
    (["export-c", "quarter_car_2dof", "--problem", "full7_knee4", "--out", "o"], "is a fit of model"),
    (["export-c", "full_car_7dof", "--problem", "nosuch", "--out", "o"], "unknown problem 'nosuch'"),
    (["export-c", "full_car_7dof", "--fitted", "missing.json", "--out", "o"], "does not exist"),
])
def test_cli_bad_input_exit_2_no_output(capsys, tmp_path, argv, message):
    (tmp_path / "afile").write_text("x")
    rc, out, err = _cli(capsys, *argv)
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_cli_missing_compiler_exit_2(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    rc, out, err = _cli(capsys, "export-c", "quarter_car_2dof", "--quick", "--out", "o")
    assert rc == 2 and "C compiler '/nonexistent/cc'" in err
    assert not (tmp_path / "o").exists()


def test_fitted_file_with_unknown_parameter(capsys, tmp_path):
    (tmp_path / "fit.json").write_text(json.dumps({"params": {"c9": 1.0}, "success": True}))
    rc, out, err = _cli(capsys, "export-c", "full_car_7dof", "--fitted", "fit.json", "--out", "o")
    assert rc == 2 and "params.c9 is not a parameter of model 'full_car_7dof'" in err


def test_a_fit_that_did_not_converge_is_not_exported(capsys, tmp_path):
    (tmp_path / "fit.json").write_text(json.dumps({"params": {"cf": 1000.0}, "success": False,
                                                   "status": "Maximum_Iterations_Exceeded"}))
    rc, out, err = _cli(capsys, "export-c", "full_car_7dof", "--fitted", "fit.json", "--out", "o")
    assert rc == 2 and "did not converge (status Maximum_Iterations_Exceeded)" in err
    assert not (tmp_path / "o").exists()


def test_automatic_compilation_falls_back_when_the_cache_cannot_be_written(tmp_path, monkeypatch):
    """compiled=None (the default) compiles long laps; if that cannot be done, the fit still runs
    in CasADi's virtual machine and says why; compiled=True raises instead."""
    import dataclasses

    from damper_casadi.errors import CodegenError
    from damper_casadi.fit.problem_file import build_problem, load_problem_spec

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DAMPER_CASADI_CACHE", str(blocker))
    auto = build_problem(load_problem_spec("half4_linear"), quick=True)
    monkeypatch.setattr(type(auto), "COMPILE_FROM_STEPS", 10)  # make the short lap "long"
    assert auto.compiled is None and auto.use_compiled()
    tr = auto.transcribe()
    assert tr.compiled is False and "cannot be created" in tr.compile_error
    res = auto.solve()
    assert res.success and res.options["compiled"] is False and "compile_error" in res.options
    with pytest.raises(CodegenError, match="cannot be created"):
        dataclasses.replace(auto, compiled=True).transcribe()
