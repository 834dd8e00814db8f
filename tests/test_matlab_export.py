"""#24 item 2: the MATLAB / Simulink path of export-c, checked without MATLAB.

The MEX gateway and the S-functions CasADi's generator writes are compiled here with the
system C compiler against stand-ins of ``mex.h`` and ``simstruc.h`` (tests/data/matlab, our own,
no MathWorks code) and called the way MATLAB and Simulink call them, on the example's inputs
read back from ``example_inputs.mat``: every function's outputs must equal the exported C
library's (through ``casadi.external``) to 1e-12. What this cannot show: that they build with
MATLAB's own headers and ``mex``, and run inside MATLAB or Simulink."""

import json
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.io import loadmat

from damper_casadi.codegen import export_c
from damper_casadi.codegen.export import shared_library_name
from damper_casadi.compiled.build import compiler

needs_cc = pytest.mark.needs_cc  # skipped where no C compiler is found (conftest.py); CI has one

STUBS = Path(__file__).parent / "data" / "matlab"
LIB = "damper_half_car_4dof"


def _inputs(mat: dict, fn: dict) -> list[np.ndarray]:
    out = []
    for port in fn["inputs"]:
        a = np.asarray(mat[port["name"]], dtype=float)
        assert a.shape == tuple(port["shape"]), (fn["name"], port["name"], a.shape)
        out.append(a)
    return out


def _library_outputs(folder: Path, fn: dict, ins) -> list[np.ndarray]:
    ext = ca.external(fn["name"], str(folder / shared_library_name(LIB)))
    return [np.array(v) for v in ext.call([ca.DM(a) for a in ins])]


def _cc(args, cwd):
    r = subprocess.run([compiler(), "-O1", "-Wall", *args, "-lm"], capture_output=True, text=True, cwd=cwd)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.fixture(scope="module")
def mex_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("mex") / "car"
    summary = export_c("half_car_4dof", out, quick=True, target="mex")
    return out, summary


@needs_cc
def test_the_mex_gateway_computes_what_the_library_does(mex_export):
    out, summary = mex_export
    assert summary["target"] == "mex" and summary["matlab"]["gateway"] == f"{LIB}_mex"
    assert set(summary["matlab"]["files"]) == {f"{LIB}_mex.c", "build.m", "example.m", "example_inputs.mat"}
    _cc(["-DMATLAB_MEX_FILE", f"-I{STUBS}", f"{LIB}_mex.c", str(STUBS / "mex_harness.c"), "-o", "mex_run"], out)
    mat = loadmat(str(out / "example_inputs.mat"))
    manifest = json.loads((out / "manifest.json").read_text())
    for fn in manifest["functions"]:
        ins = _inputs(mat, fn)
        text = f"{fn['name']} {len(fn['outputs'])} {len(ins)}\n" + "".join(
            f"{a.shape[0]} {a.shape[1]}\n" + " ".join(repr(float(v)) for v in a.ravel(order="F")) + "\n" for a in ins)
        (out / "in.txt").write_text(text)
        r = subprocess.run(["./mex_run", "in.txt"], capture_output=True, text=True, cwd=out)
        assert r.returncode == 0, (fn["name"], r.stderr)
        vals = r.stdout.split()
        want = _library_outputs(out, fn, ins)
        k = 0
        for w in want:
            m, n = int(vals[k]), int(vals[k + 1])
            got = np.array([float(v) for v in vals[k + 2:k + 2 + m * n]]).reshape((m, n), order="F")
            k += 2 + m * n
            assert got.shape == w.shape, fn["name"]
            np.testing.assert_allclose(got, w, rtol=1e-12, atol=1e-12 * max(float(np.max(np.abs(w))), 1.0),
                                       err_msg=fn["name"])
    # a wrong function name is MATLAB's error, not a crash
    (out / "bad.txt").write_text("no_such_function 1 0\n")
    r = subprocess.run(["./mex_run", "bad.txt"], capture_output=True, text=True, cwd=out)
    assert r.returncode == 3 and "Possible values" in r.stderr


@needs_cc
def test_the_matlab_files_name_what_they_call(mex_export):
    out, _ = mex_export
    mat = loadmat(str(out / "example_inputs.mat"), simplify_cells=True)
    sim = mat["ports"][f"{LIB}_simulate"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(sim["X"]["elements"]) == [s["name"] for s in manifest["state_order"]]
    assert list(sim["X"]["units"]) == [s["unit"] for s in manifest["state_order"]]
    par = mat["manifest"]["parameters"]
    assert list(par["names"]) == [r["name"] for r in manifest["parameter_order"]]
    np.testing.assert_array_equal(par["values"], [r["value"] for r in manifest["parameter_order"]])
    np.testing.assert_array_equal(mat["p"].ravel(), par["values"])  # the example's p is the set's values
    assert mat["manifest"]["model"] == "half_car_4dof"
    assert mat["U"].shape[1] == 200 and mat["h"] == pytest.approx(0.005)
    example = (out / "example.m").read_text()
    assert f"[X, Y] = {LIB}_mex('{LIB}_simulate', in.x0, in.U, in.p, in.h);" in example
    assert f"mex('-O', '-output', fullfile(here, '{LIB}_mex'), fullfile(here, '{LIB}_mex.c'));" in \
        (out / "build.m").read_text()


@needs_cc
def test_the_s_functions_compute_what_the_library_does(tmp_path):
    out = tmp_path / "sf"
    summary = export_c("half_car_4dof", out, quick=True, target="sfunction")
    blocks = summary["matlab"]["sfunctions"]
    assert f"sfun_{LIB}_rhs" in blocks and not any(b.endswith("_simulate") for b in blocks)
    mat = loadmat(str(out / "example_inputs.mat"))
    fns = {f["name"]: f for f in json.loads((out / "manifest.json").read_text())["functions"]}
    for block in blocks:
        fn = fns[block[len("sfun_"):]]
        _cc([f"-I{STUBS}", f"-I{out}", f'-DSFUN_SOURCE="{block}.c"', str(STUBS / "sfun_harness.c"),
             f"{LIB}_sfun.c", "-o", "sf_run"], out)
        ins = _inputs(mat, fn)
        (out / "in.txt").write_text(" ".join(repr(float(v)) for a in ins for v in a.ravel(order="F")) + "\n")
        r = subprocess.run(["./sf_run", "in.txt"], capture_output=True, text=True, cwd=out)
        assert r.returncode == 0, (block, r.stderr)
        lines = r.stdout.splitlines()
        n_in, n_out, ts = lines[0].split()
        assert (int(n_in), int(n_out), float(ts)) == (len(ins), len(fn["outputs"]), -1.0)  # inherited sample time
        for i, a in enumerate(ins):  # each port sized as the function's, direct feedthrough
            assert lines[1 + i].split() == ["in", str(a.shape[0]), str(a.shape[1]), "1"]
        vals = np.array([float(v) for v in lines[1 + int(n_in) + int(n_out):]])
        want = np.concatenate([w.ravel(order="F") for w in _library_outputs(out, fn, ins)])
        np.testing.assert_allclose(vals, want, rtol=1e-12, atol=1e-12 * max(float(np.max(np.abs(want))), 1.0),
                                   err_msg=block)
    # exporting the plain library into the same folder leaves none of the Simulink files behind
    export_c("half_car_4dof", out, quick=True)
    assert not list(out.glob("sfun_*")) and not (out / "build.m").exists()


@needs_cc
def test_the_car_block_holds_the_whole_car_with_continuous_states(tmp_path):
    """sfun_<lib>_car: the car's states inside the block, its derivatives and outputs the
    library's at a state and input (through the dialog parameters p and x0), a parameter
    vector of the wrong length refused, and car_example.m building a model around it."""
    out = tmp_path / "sf"
    summary = export_c("half_car_4dof", out, quick=True, target="sfunction")
    assert {f"sfun_{LIB}_car.c", f"{LIB}_car_model.c", "car_example.m"} <= set(summary["matlab"]["files"])
    mat = loadmat(str(out / "example_inputs.mat"))
    p, x0, u = (np.asarray(mat[k], dtype=float).ravel() for k in ("p", "x0", "u"))
    x = x0 + 0.01 * np.sin(np.arange(x0.size) + 1.0)  # off the equilibrium: every term of the rhs counts
    (out / "in.txt").write_text(" ".join(repr(float(v)) for v in np.concatenate([p, x0, u, x])) + "\n")
    _cc([f"-I{STUBS}", f"-I{out}", f'-DSFUN_SOURCE="sfun_{LIB}_car.c"', str(STUBS / "car_harness.c"),
         f"{LIB}_car_model.c", "-o", "car_run"], out)
    r = subprocess.run(["./car_run", "in.txt"], capture_output=True, text=True, cwd=out)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    head = lines[0].split()
    ny = len(json.loads((out / "manifest.json").read_text())["output_order"])
    assert head == ["cont", str(x0.size), "in", str(u.size), "1", "out", str(ny), "0"]  # continuous, feedthrough
    vals = np.array([float(v) for v in lines[1:]])
    np.testing.assert_array_equal(vals[: x0.size], x0)  # mdlInitializeConditions: the x0 parameter
    lib = str(out / shared_library_name(LIB))
    y = np.array(ca.external(f"{LIB}_outputs", lib)(x, u, p)).ravel()
    dx = np.array(ca.external(f"{LIB}_rhs", lib)(x, u, p)).ravel()
    got_y, got_dx = vals[x0.size:x0.size + ny], vals[x0.size + ny:]
    np.testing.assert_allclose(got_y, y, rtol=1e-12, atol=1e-12 * max(float(np.max(np.abs(y))), 1.0))
    np.testing.assert_allclose(got_dx, dx, rtol=1e-12, atol=1e-12 * max(float(np.max(np.abs(dx))), 1.0))
    bad = subprocess.run(["./car_run", "in.txt", "short"], capture_output=True, text=True, cwd=out)
    assert bad.returncode == 4 and f"sfun_{LIB}_car: parameter 1 (p) must be a real vector of the {p.size}" in bad.stdout
    example = (out / "car_example.m").read_text()
    assert f"'FunctionName', 'sfun_{LIB}_car'" in example and "'Parameters', 'car_p, car_x0'" in example
    assert f"fullfile(here, 'sfun_{LIB}_car.c'), fullfile(here, '{LIB}_car_model.c')" in (out / "build.m").read_text()


@needs_cc
def test_a_bad_target_is_refused(tmp_path):
    from damper_casadi.errors import CodegenError

    with pytest.raises(CodegenError, match="export target 'simulink'; allowed: library, mex, sfunction"):
        export_c("half_car_4dof", tmp_path / "x", quick=True, target="simulink")
    assert not (tmp_path / "x").exists()


def test_shared_library_names_per_platform():
    assert shared_library_name("d", "linux") == "libd.so"
    assert shared_library_name("d", "darwin") == "libd.dylib"
    assert shared_library_name("d", "win32") == "d.dll"


def test_solve_out_writes_the_fit_as_a_mat_file(tmp_path, capsys):
    from damper_casadi.cli import main

    assert main(["solve", "half4_linear", "--quick", "--out", str(tmp_path)]) == 0
    assert "half4_linear.mat" in capsys.readouterr().out
    mat = loadmat(str(tmp_path / "half4_linear.mat"), simplify_cells=True)
    d = json.loads((tmp_path / "half4_linear.json").read_text())
    assert mat["status"] == d["status"] == "Solve_Succeeded" and mat["success"] == 1
    assert mat["params"]["c"] == pytest.approx(d["params"]["c"], rel=1e-15)
    assert mat["objective"] == pytest.approx(d["objective"], rel=1e-15)
    tr = mat["trajectory"]
    cols = list(tr["columns"])
    assert cols[0] == "t" and "tyre_l.load" in cols and list(tr["units"])[cols.index("tyre_l.load")] == "N"
    assert float(np.linalg.norm(tr["dW"])) == pytest.approx(d["objective"], rel=1e-6)
    assert tr["t"].shape == tr["tyre_l_load"].shape and tr["t"][1] - tr["t"][0] == pytest.approx(0.005)
