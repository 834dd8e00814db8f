"""damper_casadi: symbolic suspension models -> CasADi -> optimal dampers and inerters.

The front door: everything a script or notebook needs, importable from here::

    from damper_casadi import Model, load_problem, simulate, export_c, multistart

    problem = load_problem("full7_knee4", quick=True)   # a bundled problem (or a .toml path)
    result = problem.solve()                           # Ipopt, exact gradients
    print(result.status, result.params)

The names load on first use (``import damper_casadi`` itself imports no CasADi, SymPy or
matplotlib). The layers beneath, and who may import whom (imports point down only)::

    symbolic (SymPy) -> emit (SymPy -> CasADi) -> compiled (C build cache, compiled lap sweeps)
      -> simulate, analysis, catalog -> fit (one fit) -> studies (many fits), pipeline
      -> codegen (C export) -> cli

``damper_casadi.symbolic`` never imports CasADi; ``tests/test_layers.py`` enforces the direction.
"""

from __future__ import annotations

import importlib

from damper_casadi._version import __version__
from damper_casadi.errors import (
    AnalysisError,
    CodegenError,
    DamperCasadiError,
    EmissionError,
    InputDataError,
    ParameterError,
    TopologyError,
    UnknownNameError,
)

#: front-door name -> the module that defines it (imported on first use)
_EXPORTS = {
    # models: symbolic topologies, bundled and user model files, parameter sets
    "Model": "damper_casadi.catalog",
    "resolve_model": "damper_casadi.catalog",
    "load_parameters": "damper_casadi.catalog",
    "Topology": "damper_casadi.symbolic.topology",
    "DamperLaw": "damper_casadi.symbolic.elements",
    "derive": "damper_casadi.symbolic.lagrange",
    # inputs
    "Lap": "damper_casadi.inputs.lap",
    "simulate_lap": "damper_casadi.inputs.lapsim",
    "load_track": "damper_casadi.inputs.tracks",
    # simulation and linear analysis
    "simulate": "damper_casadi.simulate",
    "Trajectory": "damper_casadi.simulate",
    "modal_analysis": "damper_casadi.analysis.modes",
    # one fit
    "FitProblem": "damper_casadi.fit.problem",
    "FreeParameter": "damper_casadi.fit.problem",
    "FitResult": "damper_casadi.fit.result",
    "SolveError": "damper_casadi.fit.result",
    "FitSpec": "damper_casadi.fit.spec",
    "problem_from_result": "damper_casadi.fit.rebuild",
    "load_problem": "damper_casadi.fit.problem_file",
    "load_problem_spec": "damper_casadi.fit.problem_file",
    "build_problem": "damper_casadi.fit.problem_file",
    "make_lap": "damper_casadi.fit.problem_file",
    "make_roads": "damper_casadi.fit.problem_file",
    "Objective": "damper_casadi.fit.objectives",
    "CallableTerm": "damper_casadi.fit.objectives",
    "tire_optimum": "damper_casadi.fit.tire",
    "BumpStop": "damper_casadi.symbolic.elements",
    # real dampers: dyno data, a law per setting, the damper map, clicks for the car
    "read_dyno": "damper_casadi.dyno.data",
    "fit_law": "damper_casadi.dyno.lawfit",
    "fit_settings": "damper_casadi.dyno.lawfit",
    "DamperMap": "damper_casadi.dyno.damper_map",
    "read_map": "damper_casadi.dyno.damper_map",
    "map_from_fits": "damper_casadi.dyno.damper_map",
    # studies: many fits
    "multistart": "damper_casadi.studies.multistart",
    "click_search": "damper_casadi.studies.clicks",
    "ProblemRecipe": "damper_casadi.studies.batch",
    "load_sweep": "damper_casadi.studies.design_sweep",
    "run_sweep": "damper_casadi.studies.design_sweep",
    "ParetoSpec": "damper_casadi.studies.pareto",
    "run_pareto": "damper_casadi.studies.pareto",
    # the thesis's main job, deliverables
    "run_pipeline": "damper_casadi.pipeline",
    "export_c": "damper_casadi.codegen.export",
}

__all__ = [
    "AnalysisError",
    "CodegenError",
    "DamperCasadiError",
    "EmissionError",
    "InputDataError",
    "ParameterError",
    "TopologyError",
    "UnknownNameError",
    "__version__",
    *_EXPORTS,
]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        if f"{__name__}.{name}" not in _EXPORTS.values():
            # (``simulate`` is also a module's name: the import system makes the package's name
            # that module, which is callable as the function, so the function is not cached here
            # over it, where ``import damper_casadi.simulate as sim`` would find the function)
            globals()[name] = value
        return value
    raise AttributeError(f"module 'damper_casadi' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
