"""Call a generated CasADi C function through ``ctypes``, with no CasADi involved.

The generated API of a function ``f`` (CasADi's C code-generation interface)::

    int f(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
    int f_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
    casadi_int f_n_in(void), f_n_out(void);
    const casadi_int* f_sparsity_in(casadi_int i), *f_sparsity_out(casadi_int i);
    int f_checkout(void); void f_release(int mem); void f_incref(void), f_decref(void);

with ``casadi_real = double`` and ``casadi_int = long long``. Matrices are column-major;
a sparsity pattern is ``[nrow, ncol, colind[ncol+1], row[nnz]]``, or ``[nrow, ncol, 1]``
when dense.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from damper_casadi.errors import CodegenError

_int = ctypes.c_longlong
_real_p = ctypes.POINTER(ctypes.c_double)


def _sparsity(ptr) -> tuple[int, int, np.ndarray | None, np.ndarray | None]:
    nrow, ncol = int(ptr[0]), int(ptr[1])
    if int(ptr[2]) == 1:  # dense form [nrow, ncol, 1]: a column index starts with 0
        return nrow, ncol, None, None
    colind = np.array([ptr[2 + j] for j in range(ncol + 1)], dtype=int)
    nnz = colind[-1]
    row = np.array([ptr[3 + ncol + k] for k in range(nnz)], dtype=int)
    return nrow, ncol, colind, row


class CFunction:
    """One generated function in a loaded shared library."""

    def __init__(self, lib: ctypes.CDLL, name: str):
        try:
            self._f = getattr(lib, name)
        except AttributeError:
            raise CodegenError(f"the library has no function '{name}'") from None
        self.name = name
        self._f.argtypes = [ctypes.POINTER(_real_p), ctypes.POINTER(_real_p), ctypes.POINTER(_int), _real_p,
                            ctypes.c_int]
        self._f.restype = ctypes.c_int
        for suffix in ("n_in", "n_out"):
            getattr(lib, f"{name}_{suffix}").restype = _int
        for suffix in ("sparsity_in", "sparsity_out"):
            fn = getattr(lib, f"{name}_{suffix}")
            fn.restype = ctypes.POINTER(_int)
            fn.argtypes = [_int]
        self.n_in = int(getattr(lib, f"{name}_n_in")())
        self.n_out = int(getattr(lib, f"{name}_n_out")())
        self.sp_in = [_sparsity(getattr(lib, f"{name}_sparsity_in")(i)) for i in range(self.n_in)]
        self.sp_out = [_sparsity(getattr(lib, f"{name}_sparsity_out")(i)) for i in range(self.n_out)]
        work = getattr(lib, f"{name}_work")
        work.restype = ctypes.c_int
        sz = [_int() for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CodegenError(f"{name}_work failed")
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(s.value) for s in sz)
        checkout = getattr(lib, f"{name}_checkout", None)
        self._release = getattr(lib, f"{name}_release", None)
        self._checkout = checkout
        if checkout is not None:
            checkout.restype = ctypes.c_int
        if self._release is not None:
            self._release.argtypes = [ctypes.c_int]
        self._arg = (_real_p * max(self.sz_arg, 1))()
        self._res = (_real_p * max(self.sz_res, 1))()
        self._iw = (_int * max(self.sz_iw, 1))()
        self._w = np.zeros(max(self.sz_w, 1))
        self._w_p = self._w.ctypes.data_as(_real_p)

    def __call__(self, *inputs) -> list[np.ndarray]:
        """Evaluate at dense ``inputs`` (arrays of the input shapes); dense outputs."""
        if len(inputs) != self.n_in:
            raise CodegenError(f"{self.name} takes {self.n_in} inputs, got {len(inputs)}")
        keep = []
        arg = self._arg
        for i, (x, (nr, nc, colind, row)) in enumerate(zip(inputs, self.sp_in)):
            a = np.asarray(x, dtype=float)
            if a.size != nr * nc:
                raise CodegenError(f"{self.name} input {i}: expected {nr}x{nc} values, got shape {a.shape}")
            a = a.reshape((nr, nc), order="F") if a.ndim != 2 or a.shape != (nr, nc) else a
            if colind is None:
                data = np.ascontiguousarray(a.ravel(order="F"))
            else:
                data = np.array([a[row[k], j] for j in range(nc) for k in range(colind[j], colind[j + 1])])
            keep.append(data)
            arg[i] = data.ctypes.data_as(_real_p)
        res = self._res
        outs = []
        for i, (nr, nc, colind, _row) in enumerate(self.sp_out):
            nnz = nr * nc if colind is None else int(colind[-1])
            buf = np.zeros(nnz)
            outs.append(buf)
            res[i] = buf.ctypes.data_as(_real_p)
        mem = self._checkout() if self._checkout is not None else 0
        try:
            flag = self._f(arg, res, self._iw, self._w_p, mem)
        finally:
            if self._release is not None:
                self._release(mem)
        if flag != 0:
            raise CodegenError(f"{self.name} returned error flag {flag}")
        dense = []
        for buf, (nr, nc, colind, row) in zip(outs, self.sp_out):
            if colind is None:
                dense.append(buf.reshape((nr, nc), order="F"))
            else:
                m = np.zeros((nr, nc))
                for j in range(nc):
                    for k in range(colind[j], colind[j + 1]):
                        m[row[k], j] = buf[k]
                dense.append(m)
        return dense


class CLibrary:
    """A generated shared library opened with ``ctypes``."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._lib = ctypes.CDLL(str(self.path))
        except OSError as e:
            raise CodegenError(f"library '{self.path}' cannot be loaded: {e}") from None

    def function(self, name: str) -> CFunction:
        return CFunction(self._lib, name)
