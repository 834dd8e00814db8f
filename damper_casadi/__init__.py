"""damper_casadi: symbolic suspension models -> CasADi -> optimal dampers and inerters.

The pipeline (imports point down only)::

    symbolic (SymPy)  ->  emit (CasADi)  ->  analysis / nlp / codegen / cli

``damper_casadi.symbolic`` never imports CasADi; the numeric layers do.
"""

from __future__ import annotations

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

__version__ = "0.1.0"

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
]
