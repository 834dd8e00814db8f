"""C sources from CasADi functions, compiled with the system compiler, cached by content.

The generated code compiles with ``-O2 -Wall -Wextra -Werror``: CasADi's generator leaves
some parameters of its C functions unused (``iw``, ``w``, ``mem``), which ``-Wextra``
reports, so :func:`generate_sources` marks every parameter of every generated function
used (``(void)name;``) instead of silencing the warning with a flag.

Compiled libraries live in the user cache directory (``$DAMPER_CASADI_CACHE``, else
``$XDG_CACHE_HOME/damper_casadi``, else ``~/.cache/damper_casadi``) under a name made of a
SHA-256 hash of the functions' serialisation, the CasADi version, the compiler and its
flags: the same functions are compiled once per machine, and a changed function never
reuses a stale library (CasADi silently keeps the first library loaded from one path).
Processes that want the same library at once (``run``'s background builds, multi-start
workers, the test suite's xdist workers sharing one cache) build it once: the first takes a
lock beside it (``<library>.lock``, POSIX ``flock``) and the others wait, then load its build.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from damper_casadi.errors import CodegenError

CFLAGS = ("-O2", "-Wall", "-Wextra", "-Werror")
SHARED_FLAGS = ("-fPIC", "-shared")
#: a generated source above this size [bytes] compiles with -O1: the full car's largest sweep
#: functions (0.6-0.9 MB) compile in 30 % less time at -O1 and run as fast (the second-order
#: sweep 27.5 us a call against 33.4 us at -O2, the adjoint 23.6 against 20.5); the forward
#: step (0.4 MB), called most, keeps -O2
O1_ABOVE_BYTES = 350_000
#: how a library is built (part of its cache key): every function in a source of its own,
#: compiled in parallel on the machine's cores, then linked
BUILD_SCHEME = "parts-2"

_DEF = re.compile(
    r"^((?:static |CASADI_SYMBOL_EXPORT )?[A-Za-z_][\w \*]*?\b([A-Za-z_]\w*)\(([^;()]*)\)) \{$", re.M
)


def cache_dir() -> Path:
    """The folder of compiled libraries (created on first use)."""
    from damper_casadi.cachedir import cache_base

    d = cache_base() / "build"
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CodegenError(f"build cache folder '{d}' cannot be created: {e} (set DAMPER_CASADI_CACHE)") from None
    return d


def compiler() -> str:
    """Path of the C compiler: ``$CC`` if set, else ``cc`` or ``gcc`` on the PATH."""
    cc = os.environ.get("CC")
    if cc:
        path = shutil.which(cc)
        if path is None:
            raise CodegenError(f"C compiler '{cc}' (from $CC) not found; install a C compiler or unset CC")
        return path
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path is not None:
            return path
    raise CodegenError("no C compiler found (tried cc, gcc, clang on the PATH); install one or set CC")


def have_compiler() -> bool:
    try:
        compiler()
    except CodegenError:
        return False
    return True


def _mark_parameters_used(src: str) -> str:
    """Insert ``(void)p;`` for every named parameter at the top of every function body."""

    def fix(m: re.Match) -> str:
        params = m.group(3).strip()
        if not params or params == "void":
            return m.group(0)
        names = []
        for decl in params.split(","):
            tok = re.findall(r"[A-Za-z_]\w*", decl)
            if tok:
                names.append(tok[-1])
        casts = " ".join(f"(void){n};" for n in names)
        return f"{m.group(1)} {{\n  {casts}"

    return _DEF.sub(fix, src)


def generate_sources(functions: list[ca.Function], name: str, directory: str | Path) -> tuple[Path, Path]:
    """Write ``<name>.c`` and ``<name>.h`` with every function (and nothing else) into ``directory``."""
    directory = Path(directory)
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True, "casadi_int": "long long int"})
    for f in functions:
        cg.add(f)
    cg.generate(str(directory) + os.sep)
    c_path, h_path = directory / f"{name}.c", directory / f"{name}.h"
    c_path.write_text(_mark_parameters_used(c_path.read_text()))
    return c_path, h_path


def compile_files(sources: list[Path], output: Path, shared: bool = True, extra: tuple = (),
                  libs: tuple = ()) -> None:
    """Compile ``sources`` to ``output`` with :data:`CFLAGS` (then ``extra``: a later ``-O``
    wins; ``libs`` after the sources, ``None`` for an object file that links nothing); the
    compiler's message on failure."""
    cmd = [compiler(), *CFLAGS, *(SHARED_FLAGS if shared else ()), *extra, *map(str, sources), "-o", str(output),
           *(() if libs is None else (*libs, "-lm"))]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise CodegenError(f"the C compiler could not be run ({' '.join(cmd[:1])}): {e}") from None
    if r.returncode != 0:
        msg = (r.stderr or r.stdout).strip().splitlines()
        head = "\n".join(msg[:20]) or "(no message)"
        raise CodegenError(f"compiling {', '.join(s.name for s in sources)} with {cmd[0]} failed "
                           f"(exit {r.returncode}):\n{head}")
    if not output.is_file() or output.stat().st_size == 0:
        raise CodegenError(f"the C compiler {cmd[0]} exited 0 but wrote no output '{output.name}' (is $CC a "
                           f"C compiler?)")


def compile_parallel(sources: list[Path], output: Path, extra: tuple = ()) -> None:
    """The shared library of ``sources``: each compiled to an object on its own (``-O1`` above
    :data:`O1_ABOVE_BYTES`), as many at once as the machine has cores, largest first, then
    linked; the compiler's message on failure."""
    from concurrent.futures import ThreadPoolExecutor

    if len(sources) == 1:
        compile_files(sources, output, extra=(*extra, *_size_flags(sources[0], extra)))
        return
    order = sorted(sources, key=lambda p: -p.stat().st_size)
    objects = {src: src.with_suffix(".o") for src in sources}

    def one(src):
        compile_files([src], objects[src], shared=False, extra=("-fPIC", "-c", *extra, *_size_flags(src, extra)),
                      libs=None)

    with ThreadPoolExecutor(max_workers=max(1, min(len(order), os.cpu_count() or 1))) as ex:
        for fut in [ex.submit(one, src) for src in order]:
            fut.result()
    compile_files([objects[s] for s in sources], output, extra=extra)


#: the environment variable that sets the optimisation of the build cache's libraries: "2" (the
#: default: -O2, -O1 above O1_ABOVE_BYTES), "1" or "0". -O0 compiles the full car's sweeps about
#: seven times faster and runs them slower: the test suite's choice, whose quick laps spend more
#: in the compiler than in the libraries (a library's level is part of its cache key)
OPTIMIZE_ENV = "DAMPER_CASADI_OPTIMIZE"


def optimize_level() -> int:
    """The build cache's optimisation level (:data:`OPTIMIZE_ENV`)."""
    raw = os.environ.get(OPTIMIZE_ENV, "2").strip()
    if raw not in ("0", "1", "2"):
        raise CodegenError(f"{OPTIMIZE_ENV} = {raw!r}: allowed 0, 1 or 2 (the C compiler's -O level of the "
                           "build cache's libraries; unset: 2)")
    return int(raw)


def _size_flags(src: Path, extra: tuple = ()) -> tuple:
    if any(f.startswith("-O") for f in extra):  # the library's own level (a simulation's -O0)
        return ()
    level = optimize_level()
    if level != 2:
        return (f"-O{level}",)
    return ("-O1",) if src.stat().st_size > O1_ABOVE_BYTES else ()


def library_key(functions: list[ca.Function], name: str, extra: tuple = (),
                extra_sources: dict | None = None) -> str:
    h = hashlib.sha256()
    level = optimize_level()
    for part in (ca.__version__, compiler(), " ".join(CFLAGS + SHARED_FLAGS + tuple(extra)), name, BUILD_SCHEME,
                 str(O1_ABOVE_BYTES), *([] if level == 2 else [f"-O{level}"])):
        h.update(part.encode())
        h.update(b"\0")
    for fname, text in sorted((extra_sources or {}).items()):
        h.update(fname.encode() + b"\0" + text.encode() + b"\0")
    for f in functions:
        h.update(f.serialize().encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def build_library(functions: list[ca.Function], name: str, extra: tuple = (),
                  extra_sources: dict | None = None) -> tuple[Path, bool]:
    """The compiled library of ``functions`` from the cache, building it on a miss.

    Returns the library's path and whether it came from the cache. The sources, generated
    and compiled in a private temporary folder, are kept beside the library as
    ``<library>.c`` / ``.h`` for export. ``extra_sources`` (file name -> C text) are compiled
    with them (they may include the generated ``<name>.h``).
    """
    key = library_key(functions, name, extra, extra_sources)
    d = cache_dir()
    lib = d / f"{name}_{key}.so"
    if _cached(lib):
        return lib, True
    with _build_lock(lib):
        if _cached(lib):  # another process built it while this one waited
            return lib, True
        _build(functions, name, extra, extra_sources, d, lib)
    return lib, False


def _cached(lib: Path) -> bool:
    return lib.exists() and lib.with_suffix(".c").exists() and lib.with_suffix(".h").exists() and _intact(lib)


@contextlib.contextmanager
def _build_lock(lib: Path):
    """Hold ``<library>.lock`` while building ``lib`` (other processes building it wait). Where
    ``fcntl`` is missing (not POSIX) there is no lock: two builds may race, each written
    atomically, and the library is one of them."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(lib.with_suffix(".lock"), "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _build(functions, name: str, extra: tuple, extra_sources, d: Path, lib: Path) -> None:
    """Generate and compile the library into a private folder, then move it into place."""
    with tempfile.TemporaryDirectory(prefix=f".{name}_", dir=d) as tmp:
        c_path, h_path = generate_sources(functions, name, tmp)  # one source: kept for export-c
        parts = [c_path]
        if len(functions) > 1:
            parts = []
            for k, f in enumerate(functions):
                part = Path(tmp) / f"part{k}"
                part.mkdir()
                parts.append(generate_sources([f], f"{name}_part{k}", part)[0])
        others = []
        for fname, text in (extra_sources or {}).items():
            others.append(Path(tmp) / fname)
            others[-1].write_text(text)
        out = Path(tmp) / "lib.so"
        compile_parallel([*parts, *others], out, extra=extra)
        record = _digests(out, c_path, h_path)
        os.replace(c_path, lib.with_suffix(".c"))
        os.replace(h_path, lib.with_suffix(".h"))
        os.replace(out, lib)
        tmp_record = Path(tmp) / "record"
        tmp_record.write_text(record)
        os.replace(tmp_record, lib.with_suffix(".sha256"))


def _digests(lib: Path, c: Path, h: Path) -> str:
    return " ".join(f"{p.stat().st_size}:{hashlib.sha256(p.read_bytes()).hexdigest()}" for p in (lib, c, h))


def _intact(lib: Path) -> bool:
    """A cached library and its sources are what was built: sizes and SHA-256 as recorded
    (a truncated library would crash the process that loads it -- a bus error, no message --
    and a corrupt source would be copied into an export). No record: built before the
    records, rebuilt once. Hashed once per process and file version (size and mtime), not at
    every cache hit of a fit's set-up."""
    paths = (lib, lib.with_suffix(".c"), lib.with_suffix(".h"), lib.with_suffix(".sha256"))
    try:
        stamp = tuple((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in paths)
    except OSError:
        return False
    return _intact_version(stamp)


@functools.lru_cache(maxsize=256)
def _intact_version(stamp: tuple) -> bool:
    lib, c, h, rec = (Path(p) for p, _, _ in stamp)
    try:
        return rec.read_text() == _digests(lib, c, h)
    except OSError:
        return False


def open_library(functions: list[ca.Function], name: str, opener, extra: tuple = (),
                 extra_sources: dict | None = None):
    """``opener(path)`` of the library of ``functions`` (:func:`build_library`). A cached
    library that cannot be opened (truncated, corrupted, built for another machine) is removed
    and built again once; returns ``(opened, path, cached)``."""
    lib, cached = build_library(functions, name, extra, extra_sources)
    try:
        return opener(lib), lib, cached
    except (OSError, RuntimeError) as e:
        if not cached:
            raise CodegenError(f"the library '{lib}' just built cannot be loaded: {e}") from None
    for path in (lib, lib.with_suffix(".c"), lib.with_suffix(".h"), lib.with_suffix(".sha256")):
        try:
            path.unlink()
        except OSError:
            pass
    lib, cached = build_library(functions, name, extra, extra_sources)
    try:
        return opener(lib), lib, cached
    except (OSError, RuntimeError) as e:
        raise CodegenError(f"the library '{lib}' cannot be loaded even after rebuilding it: {e}") from None


def compiled(function: ca.Function, derivatives: int = 1) -> ca.Function:
    """``function`` replaced by its cached compiled library, with its first derivatives
    (forward and reverse, one direction each) compiled too, so CasADi's AD through it uses C;
    ``derivatives=2`` adds forward-over-reverse (an exact Hessian).

    The returned external function evaluates exactly what ``function`` does.
    """
    fns = [function]
    if derivatives >= 1:
        fns += [function.forward(1), function.reverse(1)]
    if derivatives >= 2:  # forward over reverse: what an exact Hessian of the NLP needs
        fns += [function.reverse(1).forward(1)]
    fn, _, _ = open_library(fns, f"dc_{function.name()}", lambda lib: ca.external(function.name(), str(lib)))
    return fn


def maybe_compiled(function: ca.Function, required: bool, derivatives: int = 1) -> tuple[ca.Function, str | None]:
    """:func:`compiled`, or, when that fails and is not ``required``, ``function`` itself and
    the reason (a compiler that fails or a cache folder that cannot be written costs speed,
    not the result)."""
    try:
        return compiled(function, derivatives), None
    except CodegenError as e:
        if required:
            raise
        return function, str(e)
