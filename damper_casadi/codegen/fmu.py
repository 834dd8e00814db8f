"""``export-c --target fmu``: the car as an FMI 2.0 FMU, Model Exchange and Co-Simulation in one.

The Functional Mock-up Interface is how a vehicle model goes into Simulink, Dymola,
OpenModelica, CarMaker or a HIL rig. The FMU (``<lib>.fmu``, a zip archive) holds:

- ``modelDescription.xml``: every state (``local``, with its derivative ``der(x)``), input,
  output and model parameter (``tunable``, with its SI unit, the unit's SI base dimensions and
  the parameter's description) named as in the export's manifest, and ``fmu.step_size``, the
  Co-Simulation's longest internal step (the exported lap's step by default);
- ``binaries/<platform>/<lib>.so``: built here, for this platform;
- ``sources/``: the generated C of the model's right-hand side, outputs and step (CasADi's code
  generator) and ``fmu.c``, the FMI 2.0 interface around them, so others build it for theirs.

Model Exchange gives the right-hand side and the outputs; the importer integrates (FMPy's
CVODE, Simulink's solvers). Co-Simulation's ``fmi2DoStep`` takes the project's own step (the
export's integrator: ``radau2`` with its Newton iterations repeated to a stage residual of
1e-12, as the fits' compiled sweeps converge them, or ``rk4``), the inputs held over the
communication step as every simulation here holds them. The states start at the static
equilibrium of the exported parameter values with zero inputs; a parameter changed before
initialisation does not move them (set the states too).

CasADi's own FMU export (``DaeBuilder``) builds an FMU from a DAE of its own modelling classes;
this one wraps the functions the project already generates (the same C as the library and its
checks), so the FMU's numbers are the library's.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import sys
import time
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca
import numpy as np

from damper_casadi._version import __version__
from damper_casadi.errors import CodegenError

#: an implicit Co-Simulation step's Newton iterations stop below this stage residual, the
#: compiled sweeps' (damper_casadi.compiled.lap_sweep.STAGE_TOL)
FMU_STAGE_TOL = 1e-12
#: full Newton iterations a Co-Simulation step may add
FMU_MAX_ITER = 12
#: a step whose stage residual stays above this is an error (simulate's STAGE_RESIDUAL_TOL)
FMU_STAGE_FAIL = 1e-6
#: the name of the Co-Simulation's internal step parameter
STEP_PARAMETER = "fmu.step_size"
#: a name FMI's flat naming convention cannot carry: empty, or with a tab, line feed or carriage return
_BAD_NAME = re.compile(r"^$|[\t\n\r]")


def fmu_platform() -> str:
    """FMI 2.0's name of this platform's binaries folder (``linux64``, ``darwin64``, ``win64``)."""
    if sys.platform == "darwin":
        return "darwin64"
    if sys.platform.startswith(("win", "cygwin", "msys")):
        return "win64"
    return "linux64"


def check_fmi_names(groups: dict[str, tuple]) -> None:
    """Refuse variable names an FMU cannot carry: empty or with a tab or line break, or a name
    given to two variables (a parameter named like an output).

    Parameters
    ----------
    groups : dict
        What each group of names is (``"parameter"``, ``"output"``, ...) -> its names.

    Raises
    ------
    CodegenError
        Naming the variable and what is allowed."""
    seen: dict[str, str] = {}
    for what, names in groups.items():
        for n in names:
            if not isinstance(n, str) or _BAD_NAME.search(n):
                raise CodegenError(f"FMU export: the {what} name {n!r} cannot be an FMI variable name (FMI 2.0's flat "
                                   f"names are non-empty, without tabs or line breaks); rename it in the model")
            if n in seen:
                raise CodegenError(f"FMU export: the name {n!r} is both a {seen[n]} and a {what}; FMI variable names "
                                   f"are unique: rename one in the model")
            seen[n] = what


def _rate_unit(u: str) -> str:
    return {"m": "m/s", "rad": "rad/s", "m/s": "m/s^2", "rad/s": "rad/s^2"}.get(u, f"({u})/s" if u else "1/s")


def _base_unit(unit: str) -> str:
    """The ``<BaseUnit .../>`` of ``unit`` (its SI base dimensions, by pint), or empty."""
    from damper_casadi.params import unit_registry

    try:
        q = unit_registry().Quantity(1.0, unit.replace("^", "**")).to_base_units()
    except Exception:  # noqa: BLE001 - a unit pint does not read simply gets no base-unit record
        return ""
    names = {"kilogram": "kg", "meter": "m", "second": "s", "ampere": "A", "kelvin": "K", "mole": "mol",
             "candela": "cd", "radian": "rad"}
    attrs = []
    for dim, power in q.unit_items():
        key = names.get(dim)
        if key is None:
            return ""
        if power:
            attrs.append(f'{key}="{int(power) if float(power).is_integer() else power}"')
    factor = float(q.magnitude)
    if factor != 1.0:
        attrs.append(f'factor="{factor!r}"')
    return f"<BaseUnit {' '.join(attrs)}/>" if attrs else ""


def fmu_functions(model, integrator: str, newton: int, prefix: str) -> tuple[list, int]:
    """The CasADi functions the FMU's C calls: ``rhs``, ``outputs`` and the step (an implicit
    method's ``stage0`` and ``newton``, or RK4's ``step``), with the stage vector's length."""
    from damper_casadi.emit.dynamics import SX_OPTIONS
    from damper_casadi.emit.integrators import FULL_NEWTON, IMPLICIT, implicit_step

    dyn = model.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar), ca.SX.sym("h")
    fns = [ca.Function(prefix + "rhs", [x, u, p], [ca.densify(dyn.rhs(x, u, p))], SX_OPTIONS),
           ca.Function(prefix + "outputs", [x, u, p], [ca.densify(dyn.outputs(x, u, p))], SX_OPTIONS)]
    if integrator in IMPLICIT:
        st = implicit_step(dyn, integrator, max(int(newton), FULL_NEWTON), "full")
        Z = ca.SX.sym("Z", st.nz)

        def residual_norm(Zv):
            return ca.mmax(ca.fabs(st.residual(x, u, p, h, Zv)))

        Z0 = st.initial(x, u, p, h)
        Z1 = st.newton(x, u, p, h, Z)
        fns += [ca.Function(prefix + "stage0", [x, u, p, h], [ca.densify(Z0), residual_norm(Z0)], SX_OPTIONS),
                ca.Function(prefix + "newton", [x, u, p, h, Z], [ca.densify(Z1), residual_norm(Z1)], SX_OPTIONS)]
        return fns, st.nz
    fns.append(ca.Function(prefix + "step", [x, u, p, h], [ca.densify(dyn.rk4_step(x, u, p, h))], SX_OPTIONS))
    return fns, 0


def _c_array(values) -> str:
    return ", ".join(repr(float(v)) for v in values) or "0.0"


def write_fmu(out: Path, lib: str, model, values: dict, integrator: str, newton: int, x0, lap, say) -> dict:
    """Build ``<lib>.fmu`` in the folder ``out`` (a staging folder: the caller moves it into
    place); returns what the manifest records of it.

    Parameters
    ----------
    out : Path
    lib : str
        The FMU's model identifier (the library's name).
    model : Model
    values : dict
        Every parameter's value [SI]: the FMU's start values.
    integrator, newton
        The Co-Simulation step's method and Newton iterations.
    x0 : array
        The states' start values (the static equilibrium at ``values``).
    lap : Lap
        Its step is ``fmu.step_size``'s default, its length the default experiment's.
    say : callable
        Progress."""
    from damper_casadi.codegen.functions import input_units, state_units
    from damper_casadi.codegen.template import fill_template
    from damper_casadi.compiled.build import build_library
    from damper_casadi.emit.integrators import IMPLICIT

    dyn = model.dynamics
    names = {"state": dyn.state_names, "input": dyn.input_names, "output": dyn.output_names,
             "parameter": dyn.param_names, "derivative": tuple(f"der({s})" for s in dyn.state_names),
             "step parameter": (STEP_PARAMETER,)}
    if not dyn.output_names:
        raise CodegenError(f"FMU export of '{model.name}': the model has no outputs, so the FMU would have nothing "
                           f"to give its importer; declare outputs in the model (Output(...) in its topology)")
    check_fmi_names(names)
    nx, nu, ny, npar = dyn.nx, len(dyn.input_names), len(dyn.output_names), len(dyn.param_names)
    t0 = time.perf_counter()
    say(f"FMU: generating the right-hand side, outputs and {integrator} step, and the FMI 2.0 interface")
    prefix = f"{lib}_fmu_"
    fns, nz = fmu_functions(model, integrator, newton, prefix)
    build = out / f".{lib}_fmu"
    if build.exists():
        shutil.rmtree(build)
    src = build / "sources"
    binaries = build / "binaries" / fmu_platform()
    src.mkdir(parents=True)
    binaries.mkdir(parents=True)
    gen = f"{lib}_model"
    digest = hashlib.sha256()
    for f in fns:
        digest.update(f.serialize().encode())
    p = dyn.parameter_vector(values)
    x0 = np.asarray(x0, dtype=float).ravel()
    digest.update(np.concatenate([p, x0, [lap.dt]]).tobytes())
    hx = digest.hexdigest()
    guid = f"{{{hx[:8]}-{hx[8:12]}-{hx[12:16]}-{hx[16:20]}-{hx[20:32]}}}"
    u_first, y_first = 2 * nx, 2 * nx + nu
    p_first = y_first + ny
    hvr = p_first + npar
    work = "\n  ".join(f"grow(top, {f.name()}_work);" for f in fns)
    c = fill_template("fmu.c", model=model.name, version=__version__, gen=gen, integrator=integrator,
                      nx_last=nx - 1, der_last=2 * nx - 1, u_first=u_first, u_last=y_first - 1, y_first=y_first,
                      y_last=p_first - 1, p_first=p_first, p_last=hvr - 1, hvr=hvr, nx=nx, nu=nu, ny=ny, np=npar,
                      nz=nz, implicit=int(integrator in IMPLICIT), stage_tol=repr(FMU_STAGE_TOL),
                      stage_fail=repr(FMU_STAGE_FAIL), maxit=FMU_MAX_ITER, x_start=_c_array(x0),
                      p_start=_c_array(p), h_start=repr(float(lap.dt)), guid=guid, prefix=prefix, work_calls=work)
    binary = binaries / (f"{lib}.dylib" if sys.platform == "darwin" else
                         f"{lib}.dll" if fmu_platform() == "win64" else f"{lib}.so")
    say(f"FMU: compiling {gen}.c and fmu.c (or taking them from the build cache)")
    cached, hit = build_library(fns, gen, extra_sources={"fmu.c": c})
    say(f"FMU: binary {'from the build cache' if hit else 'compiled'}")
    shutil.copyfile(cached, binary)
    shutil.copyfile(cached.with_suffix(".c"), src / f"{gen}.c")
    shutil.copyfile(cached.with_suffix(".h"), src / f"{gen}.h")
    (src / "fmu.c").write_text(c)
    xml = model_description(model, lib, guid, x0, values, lap, state_units(model), input_units(model),
                            [f"{gen}.c", "fmu.c"])
    (build / "modelDescription.xml").write_text(xml)
    fmu = out / f"{lib}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(build.rglob("*")):
            if path.is_file():
                info = zipfile.ZipInfo(path.relative_to(build).as_posix(), date_time=(2026, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                z.writestr(info, path.read_bytes())
    shutil.rmtree(build)
    say(f"FMU: {fmu.name} ({fmu.stat().st_size / 1024:.0f} kB, Model Exchange and Co-Simulation, "
        f"{fmu_platform()}) in {time.perf_counter() - t0:.1f} s")
    return {"file": fmu.name, "fmi_version": "2.0", "guid": guid, "kinds": ["ModelExchange", "CoSimulation"],
            "platform": fmu_platform(), "co_simulation_step": integrator, "step_size_s": float(lap.dt),
            "value_references": {"states": [0, nx - 1], "derivatives": [nx, 2 * nx - 1],
                                 "inputs": [u_first, y_first - 1] if nu else [], "outputs": [y_first, p_first - 1],
                                 "parameters": [p_first, hvr - 1] if npar else [], STEP_PARAMETER: hvr}}


def model_description(model, lib: str, guid: str, x0, values: dict, lap, s_units, u_units, sources) -> str:
    """The FMU's ``modelDescription.xml`` (FMI 2.0)."""
    from datetime import datetime, timezone

    dyn = model.dynamics
    nx, nu = dyn.nx, len(dyn.input_names)
    specs = model.specs
    p = dyn.parameter_vector(values)
    units: dict[str, str] = {}

    def unit(u):
        u = (u or "").strip()
        if u and u not in units:
            units[u] = _base_unit(u)
        return f" unit={quoteattr(u)}" if u else ""

    rows = []
    coord = {c.name: c for c in model.topology.coordinates}

    def var(name, vr, causality, variability, body, initial=None, description=""):
        attrs = [f"name={quoteattr(name)}", f'valueReference="{vr}"', f'causality="{causality}"',
                 f'variability="{variability}"']
        if initial:
            attrs.append(f'initial="{initial}"')
        if description:
            attrs.append(f"description={quoteattr(description)}")
        rows.append(f"    <ScalarVariable {' '.join(attrs)}>\n      {body}\n    </ScalarVariable>")

    n = nx // 2
    for i, s in enumerate(dyn.state_names):
        c = coord.get(s) if i < n else coord.get(dyn.state_names[i - n])
        what = f"{c.role} coordinate" if c is not None and i < n else (f"rate of {dyn.state_names[i - n]}" if i >= n
                                                                      else "state")
        var(s, i, "local", "continuous", f"<Real start={quoteattr(repr(float(x0[i])))}{unit(s_units[i])}/>",
            "exact", f"{what} (start: the static equilibrium at rest)")
    for i, s in enumerate(dyn.state_names):
        var(f"der({s})", nx + i, "local", "continuous", f'<Real derivative="{i + 1}"{unit(_rate_unit(s_units[i]))}/>',
            None, f"time derivative of {s}")
    for i, s in enumerate(dyn.input_names):
        inp = model.topology.inputs[i]
        var(s, 2 * nx + i, "input", "continuous", f'<Real start="0.0"{unit(u_units[i])}/>', None,
            getattr(inp, "description", "") or f"input {s}")
    y_first = 2 * nx + nu
    out_desc = {o.name: getattr(o, "description", "") for o in dyn.eom.outputs}
    for i, s in enumerate(dyn.output_names):
        var(s, y_first + i, "output", "continuous", f"<Real{unit(dyn.output_units[i])}/>", "calculated",
            out_desc.get(s, ""))
    p_first = y_first + len(dyn.output_names)
    for i, s in enumerate(dyn.param_names):
        spec = specs.get(s)
        u = spec.si_unit if spec is not None and spec.kind != "unspecified" else ""
        var(s, p_first + i, "parameter", "tunable", f"<Real start={quoteattr(repr(float(p[i])))}{unit(u)}/>",
            "exact", spec.description if spec is not None else "")
    hvr = p_first + len(dyn.param_names)
    var(STEP_PARAMETER, hvr, "parameter", "fixed", f"<Real start={quoteattr(repr(float(lap.dt)))}{unit('s')}/>",
        "exact", "Co-Simulation: the longest internal step of the integrator [s]")
    index_out = [y_first + i + 1 for i in range(len(dyn.output_names))]
    index_der = [nx + i + 1 for i in range(nx)]
    unknowns = "\n".join(f'      <Unknown index="{k}"/>' for k in index_out)
    ders = "\n".join(f'      <Unknown index="{k}"/>' for k in index_der)
    initial = "\n".join(f'      <Unknown index="{k}"/>' for k in sorted(index_der + index_out))
    unit_defs = "\n".join(f"    <Unit name={quoteattr(u)}>{b}</Unit>" if b else f"    <Unit name={quoteattr(u)}/>"
                          for u, b in units.items())
    unit_block = f"  <UnitDefinitions>\n{unit_defs}\n  </UnitDefinitions>\n" if units else ""
    files = "".join(f"<File name={quoteattr(s)}/>" for s in sources)
    caps = ('canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" '
            'providesDirectionalDerivative="false"')
    when = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    desc = f"{model.name} ({model.params_ref}): damper_casadi's generated equations of motion"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(model.name)} guid="{guid}" description={quoteattr(desc)}
  generationTool="damper_casadi {__version__}" generationDateAndTime="{when}" variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="{lib}" {caps}>
    <SourceFiles>{files}</SourceFiles>
  </ModelExchange>
  <CoSimulation modelIdentifier="{lib}" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" {caps}>
    <SourceFiles>{files}</SourceFiles>
  </CoSimulation>
{unit_block}  <DefaultExperiment startTime="0.0" stopTime="{float(lap.duration)!r}" stepSize="{float(lap.dt)!r}"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
    <Derivatives>
{ders}
    </Derivatives>
    <InitialUnknowns>
{initial}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
