"""The MATLAB and Simulink side of ``export-c``: ``--target mex`` and ``--target sfunction``.

Both come from CasADi's own code generator (options ``mex`` and ``with_sfunction``), from the
same CasADi functions as the C library, into the export folder:

- ``mex``: ``<lib>_mex.c``, one MEX gateway for every exported function (the first argument
  names the function: ``X = <lib>_mex('<lib>_simulate', x0, U, p, h)``), ``build.m`` (``mex``
  with MATLAB's configured C compiler), ``example.m`` (the whole-lap simulation of the
  example's inputs, plotted), ``example_inputs.mat`` (those inputs and every port's element
  names and units);
- ``sfunction``: ``<lib>_sfun.c`` / ``.h`` and a level-2 C S-function ``sfun_<function>.c``
  for each per-step function (right-hand side, steps, outputs, damper forces; the whole-lap
  simulation is a batch function, not a block), ``build.m`` for them, and the same
  ``example_inputs.mat``; and the whole car as one block with continuous states,
  ``sfun_<lib>_car.c`` (the template ``templates/sfun_car.c`` around ``<lib>_car_model.c``),
  with ``car_example.m`` building a Simulink model around it.

Without MATLAB the gateway and the S-functions are compiled here against small stand-ins for
``mex.h`` and ``simstruc.h`` and run on the example's inputs (``tests/test_matlab_export.py``):
what that proves is that the generated sources are complete C that computes the same numbers
as the library through MATLAB's calling convention; that they build with MATLAB's own headers
and ``mex`` is not tested here.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from damper_casadi.errors import CodegenError
from damper_casadi.fit.matfile import cell_array, mat_field

TARGETS = ("library", "mex", "sfunction")


def write_inputs_mat(path: Path, exported: list, base: dict, manifest: dict | None = None) -> None:
    """``example_inputs.mat``: the example's value of every input port the exported functions
    take (x, x0, u, U, u_last, p, theta, h, v ...), for each function a struct of its ports'
    element names and units (``ports.<function>.<port>.elements`` / ``.units``), and the
    manifest's model, integrator and orders (``manifest.parameters.names`` / ``.units`` /
    ``.values``, ``manifest.states``, ``manifest.inputs``, ``manifest.outputs``)."""
    from scipy.io import savemat

    data: dict = {}
    if manifest:
        def order(key):
            rows = manifest.get(key) or []
            return {"names": cell_array([r["name"] for r in rows]), "units": cell_array([r["unit"] for r in rows])}

        data["manifest"] = {
            "model": manifest.get("model", ""), "integrator": manifest.get("integrator", ""),
            "generator": manifest.get("generator", ""), "symbol_prefix": manifest.get("symbol_prefix", ""),
            "states": order("state_order"), "inputs": order("input_order"), "outputs": order("output_order"),
            "parameters": {**order("parameter_order"),
                           "values": np.array([float(r["value"]) for r in manifest.get("parameter_order") or []])}}
    ports: dict = {}
    for e in exported:
        ports[mat_field(e.name)] = {
            mat_field(p.name): {"elements": cell_array(p.elements), "units": cell_array(p.units), "shape": [p.rows, p.cols],
                                "description": p.description}
            for p in (*e.inputs, *e.outputs)}
        for p in e.inputs:
            if p.name in base and p.name not in data:
                data[p.name] = np.asarray(base[p.name], dtype=float).reshape((p.rows, p.cols), order="F")
            elif p.name == "v" and "v" not in data:
                data["v"] = np.linspace(-0.5, 0.5, p.rows).reshape((p.rows, 1))
    data["ports"] = ports
    savemat(str(path), data, long_field_names=True, do_compression=True)


def _call(e, lib: str, gateway: str) -> str:
    ins = ", ".join(f"in.{p.name}" for p in e.inputs)
    outs = ", ".join(p.name for p in e.outputs)
    return f"[{outs}] = {gateway}('{e.name}', {ins});"


def write_mex(tmp: Path, lib: str, exported: list, model) -> list[str]:
    """The MEX gateway, build.m and example.m; returns the names written."""
    gateway = f"{lib}_mex"
    cg = ca.CodeGenerator(f"{gateway}.c", {"mex": True, "with_header": False})
    for e in exported:
        cg.add(e.function)
    cg.generate(str(tmp) + "/")
    sim = next((e for e in exported if e.name.endswith("_simulate")), None)
    if sim is None:
        raise CodegenError("mex target: no whole-lap simulation among the exported functions")
    calls = "\n".join(f"%   {_call(e, lib, gateway)}" for e in exported)
    (tmp / "build.m").write_text(f"""% Build the MEX gateway of the damper_casadi export of model '{model.name}'.
% Needs MATLAB with a supported C compiler (mex -setup C). Run it from anywhere:
%   run('path/to/this/folder/build.m')
here = fileparts(mfilename('fullpath'));
mex('-O', '-output', fullfile(here, '{gateway}'), fullfile(here, '{gateway}.c'));
""")
    (tmp / "example.m").write_text(f"""% The exported car '{model.name}' from MATLAB: build it (build.m), then run this script.
% Every function is one call of the gateway, its name first (column-major dense matrices,
% SI units; each port's element names and units are in example_inputs.mat's 'ports'):
{calls}
here = fileparts(mfilename('fullpath'));
if ~exist('{gateway}', 'file')
    run(fullfile(here, 'build.m'));
end
addpath(here);
in = load(fullfile(here, 'example_inputs.mat'));
{_call(sim, lib, gateway)}
names = in.ports.{mat_field(sim.name)}.X.elements;
units = in.ports.{mat_field(sim.name)}.X.units;
t = (1:size(X, 2)) * in.h;
fprintf('final state after %d steps of %g s:\\n', size(X, 2), in.h);
for i = 1:numel(names)
    fprintf('  %-16s %+.10e %s\\n', names{{i}}, X(i, end), units{{i}});
end
plot(t, X(1:numel(names) / 2, :)); xlabel('t [s]'); legend(names(1:numel(names) / 2), 'Interpreter', 'none');
title('{model.name}: coordinates over the example lap');
""")
    return [f"{gateway}.c", "build.m", "example.m"]


def sfunction_functions(exported: list) -> list:
    """The per-step functions an S-function block is made of (not the whole-lap simulation)."""
    return [e for e in exported if not e.name.endswith("_simulate") and "objective" not in e.name]


def write_sfunctions(tmp: Path, lib: str, exported: list, model) -> list[str]:
    """Level-2 C S-functions of the per-step functions and their build.m; returns the names written."""
    blocks = sfunction_functions(exported)
    if not blocks:
        raise CodegenError("sfunction target: no per-step function to make a block of")
    import contextlib

    cg = ca.CodeGenerator(f"{lib}_sfun.c", {"with_header": True, "with_sfunction": True})
    for e in blocks:
        cg.add(e.function)
    # CasADi writes the S-functions into the working directory (not the generate() prefix):
    # generate inside the export's private staging folder
    with contextlib.chdir(tmp):
        cg.generate()
    names = [f"{lib}_sfun.c", f"{lib}_sfun.h"] + [f"sfun_{e.name}.c" for e in blocks]
    missing = [n for n in names if not (tmp / n).is_file()]
    if missing:
        raise CodegenError(f"sfunction target: CasADi's generator did not write {', '.join(missing)}")
    names += write_car_block(tmp, lib, model)
    lines = "\n".join(f"mex('-O', '-output', fullfile(here, 'sfun_{e.name}'), fullfile(here, 'sfun_{e.name}.c'), "
                      f"fullfile(here, '{lib}_sfun.c'));" for e in blocks)
    lines += (f"\nmex('-O', '-output', fullfile(here, 'sfun_{lib}_car'), fullfile(here, 'sfun_{lib}_car.c'), "
              f"fullfile(here, '{lib}_car_model.c'));")
    ports = "\n".join(f"%   sfun_{e.name}: inputs {', '.join(f'{p.name}[{p.rows}x{p.cols}]' for p in e.inputs)}; "
                      f"outputs {', '.join(f'{p.name}[{p.rows}x{p.cols}]' for p in e.outputs)}" for e in blocks)
    (tmp / "build.m").write_text(f"""% Build the Simulink S-functions of the damper_casadi export of model '{model.name}'
% (MATLAB and Simulink with a supported C compiler: mex -setup C). Each becomes an
% S-Function block (its 'S-function name' the file's name), direct feedthrough, inherited
% sample time; ports in this order (element names and units in example_inputs.mat):
{ports}
% and the whole car as one block with continuous states (sfun_{lib}_car: input port u, output
% port y, dialog parameters p and x0; car_example.m builds a model around it)
here = fileparts(mfilename('fullpath'));
{lines}
""")
    return names + ["build.m"]


def write_car_block(tmp: Path, lib: str, model) -> list[str]:
    """``sfun_<lib>_car.c``: the whole car as one level-2 C S-function with continuous states
    (Simulink's solver integrates them), its generated right-hand side and outputs
    ``<lib>_car_model.c`` / ``.h`` (the parameters an input, in the manifest's order) and
    ``car_example.m``, which builds a Simulink model around the block; the names written."""
    from damper_casadi._version import __version__
    from damper_casadi.codegen.functions import parameter_order
    from damper_casadi.codegen.template import fill_template
    from damper_casadi.compiled.build import generate_sources
    from damper_casadi.emit.dynamics import SX_OPTIONS

    dyn = model.dynamics
    nx, nu, npar, ny = dyn.nx, len(dyn.input_names), len(dyn.param_names), len(dyn.output_names)
    if ny == 0:
        raise CodegenError(f"sfunction target: model '{model.name}' has no outputs for the car block's output port")
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar)
    order = parameter_order(model)
    p_eq = ca.vertcat(*[p[order.index(n)] for n in dyn.param_names])
    fns = [ca.Function(f"{lib}_car_rhs", [x, u, p], [ca.densify(dyn.rhs(x, u, p_eq))], SX_OPTIONS),
           ca.Function(f"{lib}_car_outputs", [x, u, p], [ca.densify(dyn.outputs(x, u, p_eq))], SX_OPTIONS)]
    gen = f"{lib}_car_model"
    generate_sources(fns, gen, tmp)
    sizes = {k: max(int(getattr(f, f"sz_{k}")()) for f in fns) for k in ("arg", "res", "iw", "w")}
    (tmp / f"sfun_{lib}_car.c").write_text(fill_template(
        "sfun_car.c", lib=lib, model=model.name, version=__version__, gen=gen, nx=nx, nu=nu, ny=ny, np=npar,
        sz_arg=sizes["arg"], sz_res=sizes["res"], sz_iw=sizes["iw"], sz_w=sizes["w"]))
    (tmp / "car_example.m").write_text(_car_example(lib, model))
    return [f"sfun_{lib}_car.c", f"{gen}.c", f"{gen}.h", "car_example.m"]


def _car_example(lib: str, model) -> str:
    """``car_example.m``: a Simulink model of the car block driven by the example's lap."""
    dyn = model.dynamics
    outs = ", ".join(dyn.output_names[:3])
    return f"""% A Simulink model around the whole {model.name} car as one block (sfun_{lib}_car),
% driven by the example's lap: From Workspace (the inputs, held over each step) -> the car ->
% To Workspace. Run build.m first. The car is stiff with stiff dampers: an implicit solver.
here = fileparts(mfilename('fullpath'));
addpath(here);
in = load(fullfile(here, 'example_inputs.mat'));
t = (0:size(in.U, 2) - 1)' * in.h;
car_inputs = timeseries(in.U', t);           % one column per input, in the manifest's input_order
car_p = in.p;                                % the model parameters, in the manifest's parameter_order
car_x0 = in.x0;                              % the initial states, in the manifest's state_order
mdl = '{lib}_car_example';
if bdIsLoaded(mdl), close_system(mdl, 0); end
new_system(mdl);
add_block('simulink/Sources/From Workspace', [mdl '/lap'], 'VariableName', 'car_inputs', ...
          'Interpolate', 'off', 'Position', [40 40 120 80]);
add_block('simulink/User-Defined Functions/S-Function', [mdl '/car'], 'FunctionName', 'sfun_{lib}_car', ...
          'Parameters', 'car_p, car_x0', 'Position', [180 40 300 80]);
add_block('simulink/Sinks/To Workspace', [mdl '/outputs'], 'VariableName', 'car_outputs', ...
          'SaveFormat', 'Timeseries', 'Position', [360 40 440 80]);
add_line(mdl, 'lap/1', 'car/1');
add_line(mdl, 'car/1', 'outputs/1');
set_param(mdl, 'Solver', 'ode15s', 'RelTol', '1e-8', 'AbsTol', '1e-10', 'StopTime', num2str(t(end)));
out = sim(mdl);
y = out.car_outputs.Data;                    % one column per output ({outs}, ...)
plot(out.car_outputs.Time, y(:, 1)); xlabel('t [s]'); ylabel('{dyn.output_names[0]}');
"""
