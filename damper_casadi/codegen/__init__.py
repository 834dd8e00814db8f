"""Generated C of models and fit problems for use elsewhere: ``export.py`` (``export_c`` writes an
export folder: sources, header, library, manifest, example, and checks it) and ``functions.py``
(which functions are exported, with their ports). The top layer beneath the CLI: it may import the
fit and the studies. The build cache and compiler driver it uses live beneath the fit, in
:mod:`damper_casadi.compiled` (re-exported here: ``build_library``, ``cache_dir``, ``compiled``,
``have_compiler``).
"""

from damper_casadi.codegen.export import check_library, export_c
from damper_casadi.compiled.build import build_library, cache_dir, compiled, have_compiler

__all__ = ["build_library", "cache_dir", "check_library", "compiled", "export_c", "have_compiler"]
