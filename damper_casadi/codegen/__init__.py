"""Generated C of models and fit problems: sources, shared libraries, a build cache, checks.

``export_c`` writes an export folder; ``build.compiled`` swaps a CasADi function for its
cached compiled library (used by the NLP's ``compiled`` option).
"""

from damper_casadi.codegen.build import build_library, cache_dir, compiled, have_compiler
from damper_casadi.codegen.export import check_library, export_c

__all__ = ["build_library", "cache_dir", "check_library", "compiled", "export_c", "have_compiler"]
