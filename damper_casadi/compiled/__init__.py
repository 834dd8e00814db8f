"""Compiled CasADi functions, beneath the fit: ``build.py`` (the build cache and the C compiler
driver), ``clib.py`` (calling a compiled library through ctypes) and ``lap_sweep.py`` (the whole
lap's forward, adjoint and second-order loops as compiled C, which single shooting calls).
It imports only emit and errors."""
