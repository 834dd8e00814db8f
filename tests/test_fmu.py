"""``export-c --target fmu`` (#39 item 1): the full car with the knee law as an FMI 2.0 FMU,
validated by FMPy, its Co-Simulation equal to the project's own simulation and its Model
Exchange under FMPy's CVODE equal to the project's CVODES reference, on the bundled lap's
inputs; its parameters tunable."""

import dataclasses
import json
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from damper_casadi.codegen.export import export_c
from damper_casadi.codegen.fmu import check_fmi_names, write_fmu
from damper_casadi.errors import CodegenError
from damper_casadi.fit.problem_file import build_problem, load_problem_spec
from damper_casadi.simulate import drive_inputs, simulate

pytestmark = pytest.mark.needs_cc


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """full7_knee4's car (the knee law at its set's values) exported as an FMU with the fits'
    radau2 step; driven below by the problem's quick lap and road (the bundled default lap's
    first second)."""
    prob = build_problem(load_problem_spec("full7_knee4"), quick=True)
    out = tmp_path_factory.mktemp("fmu") / "export"
    summary = export_c(prob.model, out, quick=True, target="fmu", integrator="radau2")
    prob = dataclasses.replace(prob, fixed={})  # the FMU's start values: the model's own set
    return prob, out / summary["fmu"]["file"], summary


def _signals(prob):
    """The lap's inputs as FMPy reads them, each held over its step (a time given twice is a
    step in the input: FMPy applies the new value from there on)."""
    model = prob.model
    lap, roads = prob.fit_inputs()
    U = drive_inputs(model, lap, roads, prob.inputs)
    t = np.asarray(lap.t)
    tt, uu = np.repeat(t, 2)[1:], np.repeat(U, 2, axis=0)[:-1]
    sig = np.zeros(len(tt), dtype=[("time", float)] + [(n, float) for n in model.dynamics.input_names])
    sig["time"] = tt
    for j, n in enumerate(model.dynamics.input_names):
        sig[n] = uu[:, j]
    return sig, lap, roads


def _states(res, names, times):
    """The recorded states at ``times`` (an input step records a time twice: the states are
    continuous, either sample serves)."""
    t, idx = np.unique(res["time"], return_index=True)
    np.testing.assert_allclose(t, times, atol=1e-12)
    return np.column_stack([res[n] for n in names])[idx]


def _rel(a, b):
    """Each state's largest error relative to its largest magnitude; the worst of them."""
    return float(np.max(np.abs(a - b).max(axis=0) / np.maximum(np.abs(b).max(axis=0), 1e-12)))


def test_the_fmu_is_valid_fmi_2_with_both_interfaces_sources_and_units(exported):
    prob, fmu, summary = exported
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu))
    dyn = prob.model.dynamics
    assert md.fmiVersion == "2.0" and md.modelExchange is not None and md.coSimulation is not None
    assert md.numberOfEventIndicators == 0
    by = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == list(dyn.input_names)
    assert [v.name for v in md.modelVariables if v.causality == "output"] == list(dyn.output_names)
    assert len(md.derivatives) == dyn.nx
    c1f = by["c1f"]
    assert c1f.causality == "parameter" and c1f.variability == "tunable" and c1f.unit == "N*s/m"
    assert float(c1f.start) == pytest.approx(prob.base_values()["c1f"]) and c1f.description
    units = {u.name: u for u in md.unitDefinitions}
    assert units["N*s/m"].baseUnit.kg == 1 and units["N*s/m"].baseUnit.s == -1
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        lib = md.coSimulation.modelIdentifier
        assert {"modelDescription.xml", "sources/fmu.c", f"sources/{lib}_model.c", f"sources/{lib}_model.h",
                f"binaries/linux64/{lib}.so"} <= names
        z.extractall(fmu.parent / "unpacked")
    # the sources inside build elsewhere: the interface is complete C against its header alone
    import subprocess

    from damper_casadi.compiled.build import compiler

    src = fmu.parent / "unpacked" / "sources"
    r = subprocess.run([compiler(), "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", str(src / "fmu.c")],
                       capture_output=True, text=True, cwd=src)
    assert r.returncode == 0, r.stderr
    manifest = json.loads((fmu.parent / "manifest.json").read_text())
    assert manifest["fmu"]["file"] == fmu.name and manifest["target"] == "fmu"


def test_co_simulation_equals_the_projects_simulation(exported):
    prob, fmu, _ = exported
    sig, lap, roads = _signals(prob)
    model, dyn = prob.model, prob.model.dynamics
    x0 = prob.start_state()
    start = dict(zip(dyn.state_names, map(float, x0)))
    for changed in ({}, {"c1f": 2.5 * prob.base_values()["c1f"], "kf": 0.8 * prob.base_values()["kf"]}):
        res = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=float(lap.t[-1]), output_interval=lap.dt,
                                input=sig, output=list(dyn.state_names), start_values={**start, **changed})
        ref = simulate(model, lap, roads, {**prob.base_values(), **changed}, method=prob.integrator, x0=x0,
                       inputs=prob.inputs)
        assert _rel(_states(res, dyn.state_names, lap.t), ref.x) < 1e-8, changed


def test_model_exchange_under_cvode_equals_the_cvodes_reference(exported):
    prob, fmu, _ = exported
    sig, lap, roads = _signals(prob)
    dyn = prob.model.dynamics
    x0 = prob.start_state()
    res = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-10,
                            stop_time=float(lap.t[-1]), output_interval=lap.dt, input=sig,
                            output=list(dyn.state_names), start_values=dict(zip(dyn.state_names, map(float, x0))))
    ref = simulate(prob.model, lap, roads, prob.base_values(), method="cvodes", x0=x0, inputs=prob.inputs)
    assert _rel(_states(res, dyn.state_names, lap.t), ref.x) < 1e-6


def test_names_an_fmu_cannot_carry_are_refused_by_name():
    with pytest.raises(CodegenError, match=r"the name 'dW' is both a parameter and a output"):
        check_fmi_names({"parameter": ("c", "dW"), "output": ("dW",)})
    with pytest.raises(CodegenError, match=r"parameter name 'c\\tf' cannot be an FMI variable name"):
        check_fmi_names({"parameter": ("c\tf",)})
    check_fmi_names({"state": ("x1", "x1_dot"), "derivative": ("der(x1)", "der(x1_dot)")})


def test_a_model_without_outputs_is_refused_before_anything_is_written(tmp_path):
    from types import SimpleNamespace

    dyn = SimpleNamespace(state_names=("x",), input_names=(), output_names=(), param_names=(), nx=2)
    model = SimpleNamespace(name="silent", dynamics=dyn)
    with pytest.raises(CodegenError, match=r"FMU export of 'silent': the model has no outputs"):
        write_fmu(tmp_path, "damper_silent", model, {}, "rk4", 3, [0.0, 0.0], None, print)
    assert list(tmp_path.iterdir()) == []
