"""The topology search's screen evaluation in C (``drivers/screen_kernel.c``): one evaluation of
the covariance by blocks of :class:`damper_casadi.studies.screen_blocks.BlockCovariance`, with
LAPACK's ``dgees`` and BLAS's ``dgemm`` taken from SciPy's exported pointers
(``scipy.linalg.cython_lapack``, ``cython_blas``), so it links nothing of its own, and the
triangular Sylvester equations solved in it. Compiled once
per machine into the build cache (keyed by the source, the compiler and its flags), loaded once
per process; :func:`kernel` is None where no C compiler is found or the build fails (the NumPy
arithmetic is then used, the same to rounding)."""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import tempfile
from pathlib import Path

from damper_casadi.compiled.build import CFLAGS, _build_lock, cache_dir, compile_files, compiler
from damper_casadi.errors import CodegenError


def _source() -> str:
    from importlib import resources

    return resources.files("damper_casadi.compiled").joinpath("drivers", "screen_kernel.c").read_text()


def _capsule_pointer(module, name: str) -> int:
    """The address of a function SciPy exports from a Cython module (its ``__pyx_capi__``)."""
    cap = module.__pyx_capi__[name]
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
    get_ptr.restype, get_ptr.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return int(get_ptr(cap, get_name(cap)))


class ScreenKernel:
    """The loaded library: :meth:`evaluate` is ``dc_screen_evaluate`` (see the C source for its
    arguments), :meth:`work_size` the workspace it needs."""

    def __init__(self, path: Path):
        import scipy.linalg.cython_blas as blas
        import scipy.linalg.cython_lapack as lapack

        lib = ctypes.CDLL(str(path))
        vp, i64 = ctypes.c_void_p, ctypes.c_longlong
        lib.dc_screen_init.restype, lib.dc_screen_init.argtypes = ctypes.c_int, [vp, vp]
        lib.dc_screen_work.restype, lib.dc_screen_work.argtypes = i64, [i64] * 4
        lib.dc_screen_evaluate.restype = ctypes.c_int
        lib.dc_screen_evaluate.argtypes = [vp] * 10 + [ctypes.c_int, ctypes.c_double, ctypes.c_int, vp, vp, vp]
        if lib.dc_screen_init(_capsule_pointer(lapack, "dgees"), _capsule_pointer(blas, "dgemm")) != 0:
            raise CodegenError("the screen kernel: SciPy's LAPACK and BLAS pointers are missing")
        self.lib = lib
        self.evaluate = lib.dc_screen_evaluate

    def work_size(self, nx: int, nr: int, nm: int, ng: int) -> int:
        return int(self.lib.dc_screen_work(nx, nr, nm, ng))


def _library() -> Path:
    """The kernel's library in the build cache, built on a miss (under the cache's lock)."""
    src = _source()
    cc = compiler()
    key = hashlib.sha256("\0".join([src, cc, *CFLAGS]).encode()).hexdigest()[:20]
    lib = cache_dir() / f"dc_screen_kernel_{key}.so"
    if lib.is_file() and lib.stat().st_size > 0:
        return lib
    with _build_lock(lib):
        if lib.is_file() and lib.stat().st_size > 0:
            return lib
        with tempfile.TemporaryDirectory(prefix=".dc_screen_kernel_", dir=lib.parent) as tmp:
            c = Path(tmp) / "screen_kernel.c"
            c.write_text(src)
            out = Path(tmp) / "lib.so"
            compile_files([c], out)
            os.replace(out, lib)
    return lib


@functools.lru_cache(maxsize=1)
def kernel() -> ScreenKernel | None:
    """The screen kernel of this process, or None where it cannot be had (no C compiler, a
    failed build, SciPy without its exported LAPACK); ``DAMPER_CASADI_SCREEN_KERNEL=0`` turns it
    off (the NumPy arithmetic, e.g. to compare the two)."""
    if os.environ.get("DAMPER_CASADI_SCREEN_KERNEL", "1") == "0":
        return None
    try:
        return ScreenKernel(_library())
    except (CodegenError, OSError, AttributeError, KeyError, ImportError):
        return None
