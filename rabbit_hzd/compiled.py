"""Compile CasADi functions to C, cache the shared library per user, call it copy-free.

A set of :class:`casadi.Function` objects is generated into one C file (plus
optional hand-written C sources, e.g. the hybrid integrator), compiled with the
system C compiler (``gcc -O1``: as fast as ``-O3`` here and quicker to build)
and stored in a per-user cache keyed by the SHA-256 of the generated C code itself
(plus the hand-written sources, the compiler and its flags): whatever changes the
code builds a new library, and nothing else does.  A second process generating
the same code loads the library in milliseconds; the least recently used
libraries beyond ``$RABBIT_HZD_CACHE_MAX`` (default 64) are deleted.

Calls go through :meth:`casadi.Function.buffer`, which binds numpy arrays to the
function's inputs and outputs once; evaluation then costs about a microsecond
instead of the ~100 us of an ordinary ``f(x, u)`` call with DM conversion.

Without a working compiler the SX virtual machine is used instead, with a
one-line warning.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import threading
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import casadi as ca
import numpy as np

__all__ = [
    "cache_dir", "source_digest", "compile_library", "load_functions", "FastFunction",
    "CompilerUnavailable", "compiler_path", "build_or_fallback", "cse_function",
    "compilation_enabled", "cache_limit", "check_cache_dir", "CacheDirError", "CFLAGS", "DEFAULT_CACHE_MAX",
    "shared_build", "package_libraries", "compiler_problem",
]


class CompilerUnavailable(RuntimeError):
    """Raised when no C compiler can build the generated code."""


def cache_dir() -> Path:
    """Directory of compiled libraries.

    ``$RABBIT_HZD_CACHE`` if set, else ``$XDG_CACHE_HOME/rabbit_hzd``, else
    ``~/.cache/rabbit_hzd``.
    """
    env = os.environ.get("RABBIT_HZD_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rabbit_hzd"


class CacheDirError(CompilerUnavailable, ValueError):
    """The compile cache's directory cannot be made, or (for a build) not written."""


def check_cache_dir(writable: bool = True) -> Path:
    """The compile cache's directory, made if missing, or :class:`CacheDirError` naming the problem
    and the fix. ``writable=False`` accepts an existing read-only directory (a cache built before,
    e.g. in a container image: its libraries load; only a build needs to write)."""
    d = cache_dir()
    src = "$RABBIT_HZD_CACHE" if os.environ.get("RABBIT_HZD_CACHE") else "the default cache"
    try:
        if not (d.is_dir() and not writable):
            d.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(dir=d, prefix=".probe-")
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise CacheDirError(f"the compile cache {d} ({src}) cannot be used: {exc.strerror or exc}; set "
                            "RABBIT_HZD_CACHE to a writable directory") from None
    return d


def source_digest(*extra: str) -> str:
    """Short hash of ``extra`` strings and the CasADi version: a readable label of a library.

    The compile cache itself is keyed by the generated C code (see
    :func:`compile_library`), so a label that fails to change with the code can
    never serve a stale library.
    """
    h = hashlib.sha256()
    h.update(ca.__version__.encode())  # type: ignore[attr-defined]  # not in the stubs
    for e in extra:
        h.update(str(e).encode())
    return h.hexdigest()[:20]


CFLAGS = ("-O1", "-fPIC", "-shared")
"""Compiler flags of the generated libraries (part of the cache key)."""

DEFAULT_CACHE_MAX = 256
"""Libraries kept in the cache (``$RABBIT_HZD_CACHE_MAX``); the least recently used go first.  The suite alone
builds about 40 (counted in an empty cache), the benchmarks, MuJoCo and training add theirs, about 70 KB each: the
development machine's cache stood at the earlier limit, 64, after a day's work, so a run could rebuild what
another had evicted."""


def cache_limit() -> int:
    """Most libraries the cache keeps (``$RABBIT_HZD_CACHE_MAX`` or :data:`DEFAULT_CACHE_MAX`)."""
    raw = os.environ.get("RABBIT_HZD_CACHE_MAX")
    if raw is None:
        return DEFAULT_CACHE_MAX
    why = (f"RABBIT_HZD_CACHE_MAX must be a positive integer (the libraries the cache keeps), got {raw!r}: unset it "
           f"(default {DEFAULT_CACHE_MAX}) or give a count, e.g. RABBIT_HZD_CACHE_MAX=64")
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(why) from None
    if value < 1:
        raise ValueError(why)
    return value


EVICT_MIN_AGE = 600.0
"""A library used within this many seconds is never evicted (another process may be loading it)."""


_OWN_NAME = re.compile(r"^[A-Za-z0-9_]+_[0-9a-f]{24}\.so$")


def package_libraries(directory: Path) -> list[Path]:
    """The package's own libraries in ``directory``: ``NAME_<24 hex digits>.so`` files with their checksum file
    (``.sha256``) beside them, as :func:`compile_library` publishes them. Nothing else in a cache directory (a
    user's own ``*.so``, a directory) is the package's to delete."""
    out = []
    for p in directory.glob("*.so"):
        if _OWN_NAME.match(p.name) and p.is_file() and not p.is_symlink() and _checksum_path(p).is_file():
            out.append(p)
    return sorted(out)


def _evict(directory: Path, keep: Path) -> list[Path]:
    """Delete the least recently used libraries beyond :func:`cache_limit`.

    Never ``keep``, never one used in the last :data:`EVICT_MIN_AGE` seconds, and
    safe against other processes removing files at the same time.
    """
    import time

    stamped = []
    for p in package_libraries(directory):
        try:
            stamped.append((p.stat().st_mtime, p))
        except OSError:  # removed meanwhile by another process
            continue
    stamped.sort(reverse=True)
    limit = cache_limit()
    now = time.time()
    removed = []
    for mtime, p in stamped[limit:]:
        if p == keep or now - mtime < EVICT_MIN_AGE:
            continue
        try:
            p.unlink()  # a process that has it loaded keeps its mapping
            removed.append(p)
        except OSError:
            continue
        try:
            _checksum_path(p).unlink()
        except OSError:
            pass
    return removed


def cse_function(name: str, inputs: Sequence[ca.SX], outputs: Sequence[ca.SX],
                 in_names: Sequence[str], out_names: Sequence[str]) -> ca.Function:
    """A dense SX Function after common-subexpression elimination across all outputs.

    Symbolic differentiation rebuilds ``sin``/``cos`` of the same link angles many
    times; eliminating them jointly over the outputs (one ``casadi.cse`` pass on
    their concatenation) cuts, e.g., the closed-loop field from 67 trig calls to 10.
    """
    outs = [ca.densify(ca.SX(o)) for o in outputs]
    sizes = [o.numel() for o in outs]
    big = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
    offsets = [0]
    for n in sizes:
        offsets.append(offsets[-1] + n)
    parts = ca.vertsplit(big, offsets)
    outs = [ca.reshape(part, o.shape) for part, o in zip(parts, outs)]
    return ca.Function(name, list(inputs), outs, list(in_names), list(out_names))


def compilation_enabled() -> bool:
    """False when ``RABBIT_HZD_COMPILE=0`` forces the SX virtual machine (for tests and debugging)."""
    return os.environ.get("RABBIT_HZD_COMPILE", "1") != "0"


def compiler_path() -> str | None:
    """The C compiler used (``$CC``, else ``cc``/``gcc``/``clang`` on PATH), or None: also when ``$CC`` names a
    compiler that is not there (never another one in its place; :func:`compiler_problem` says so)."""
    if not compilation_enabled():
        return None
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def compiler_problem() -> str | None:
    """A ``$CC`` that names no compiler (a typo would otherwise build with another one, or not at all), or None."""
    cc = os.environ.get("CC")
    if cc and compilation_enabled() and shutil.which(cc) is None:
        return (f"CC={cc}: no such compiler on PATH; point CC at a C compiler (e.g. CC=gcc), or unset it to use cc, "
                "gcc or clang")
    return None


def compile_library(name: str, functions: Sequence[ca.Function], key: str,
                    extra_sources: Sequence[Path] = (), headers: Mapping[str, str] | None = None,
                    compile_args: Sequence[str] = (), link_args: Sequence[str] = ()) -> Path:
    """Generate, compile and cache a shared library holding ``functions``.

    Parameters
    ----------
    name : str
        Library stem (letters, digits, underscores).
    functions : sequence of casadi.Function
        Functions to generate; their names must be distinct.
    key : str
        A label mixed into the cache key.  The key is the SHA-256 of the generated
        C code, the hand-written sources, the compiler and the flags, so a change
        in any of them builds a new library; the least recently used libraries
        beyond :func:`cache_limit` are deleted after a build.
    extra_sources : sequence of Path
        Hand-written C files compiled into the same library.
    headers : mapping of file name -> text, optional
        Generated headers written next to the generated code (on the include path of
        ``extra_sources``; part of the cache key), e.g. array layouts generated from Python.
    compile_args, link_args : sequence of str
        Extra compiler arguments (before the sources, e.g. ``-I DIR``) and linker arguments (after them,
        e.g. a library to link); both part of the cache key.

    Returns
    -------
    Path
        Path of the shared library.

    Raises
    ------
    CompilerUnavailable
        If no compiler is found or compilation fails.
    """
    names = [f.name() for f in functions]
    if len(set(names)) != len(names):
        raise ValueError(f"functions must have distinct names, got {names}")
    if not compilation_enabled():
        raise CompilerUnavailable("compilation disabled by RABBIT_HZD_COMPILE=0")
    cc = compiler_path()
    if cc is None:
        raise CompilerUnavailable(compiler_problem() or "no C compiler found (set $CC or install gcc)")
    opts: dict[str, Any] = {"with_header": True, "casadi_real": "double", "casadi_int": "long long int"}

    def generator() -> ca.CodeGenerator:
        gen = ca.CodeGenerator(f"{name}.c", opts)
        for f in functions:
            gen.add(f)
        return gen

    # the key is the code itself: generated C, hand-written C, compiler, flags
    h = hashlib.sha256()
    for part in (name, key, generator().dump(), cc, " ".join(CFLAGS), " ".join(compile_args), " ".join(link_args),
                 ca.__version__):  # type: ignore[attr-defined]
        h.update(str(part).encode())
        h.update(b"\0")
    for src in extra_sources:
        h.update(Path(src).read_bytes())
    for fname, text in sorted((headers or {}).items()):
        h.update(fname.encode() + b"\0" + text.encode() + b"\0")
    cache_limit()  # a bad $RABBIT_HZD_CACHE_MAX is refused before anything is built or published
    out = cache_dir() / f"{name}_{h.hexdigest()[:24]}.so"
    if out.is_dir() and not out.is_symlink():  # never replaced or deleted: it is not the package's to remove
        raise CacheDirError(f"the compile cache entry {out} is a directory, not a library: remove it (or set "
                            "RABBIT_HZD_CACHE to another folder)")
    if _intact(out):
        try:
            os.utime(out)  # most recently used
        except OSError:
            pass
        return out
    check_cache_dir()  # a build writes: the directory must take files (else CacheDirError, a fallback)
    with _build_lock(out):
        if _intact(out):  # another process built it while this one waited
            return out
        if out.exists() and not os.access(out, os.R_OK):  # unreadable is not damaged: say what it is
            raise CacheDirError(f"the cached library {out} cannot be read (permission denied): fix its permissions "
                                "or set RABBIT_HZD_CACHE to another folder")
        if out.exists():  # damaged (truncated, overwritten): loading it could crash the process
            why = "does not match its checksum" if _checksum_path(out).exists() else "has no checksum"
            warnings.warn(f"rabbit_hzd: the cached library {out.name} {why}; rebuilding it", RuntimeWarning,
                          stacklevel=2)
            for stale in (out, _checksum_path(out)):
                try:
                    stale.unlink()
                except OSError:
                    pass
        _build(name, generator, out, cc, extra_sources, headers, compile_args, link_args)
    _evict(out.parent, keep=out)
    return out


def _checksum_path(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def _intact(lib: Path) -> bool:
    """True when ``lib`` exists and its bytes match the SHA-256 written when it was published
    (``LIB.sha256``): a truncated or overwritten library is never loaded (dlopen of a damaged
    file can kill the process with SIGBUS)."""
    try:
        want = _checksum_path(lib).read_text().strip()
        got = hashlib.sha256(lib.read_bytes()).hexdigest()
    except OSError:
        return False
    return want == got


class _build_lock:
    """An exclusive lock per library being built (``fcntl.flock`` on ``OUT.lock``): processes that
    need the same library at once (a sweep's workers, parallel tests) build it once, the others
    wait and load it. Without ``fcntl`` (not POSIX) it does nothing."""

    def __init__(self, out: Path) -> None:
        self.path = out.with_name(out.name + ".lock")
        self.fh: IO[str] | None = None

    def __enter__(self) -> _build_lock:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return self
        self.fh = open(self.path, "a")
        fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        if self.fh is not None:
            self.fh.close()  # releases the lock
            try:
                self.path.unlink()
            except OSError:
                pass


def _build(name, generator, out: Path, cc: str, extra_sources, headers, compile_args=(), link_args=()) -> None:
    """Generate, compile and publish one library (see :func:`compile_library`)."""
    with tempfile.TemporaryDirectory(prefix="rabbit_hzd_build_") as tmp:
        gen = generator()
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            gen.generate()
        finally:
            os.chdir(cwd)
        for fname, text in (headers or {}).items():
            (Path(tmp) / fname).write_text(text)
        srcs = [str(Path(tmp) / f"{name}.c")] + [str(s) for s in extra_sources]
        tmp_so = Path(tmp) / f"{name}.so"
        cmd = [cc, *CFLAGS, *compile_args, "-I", tmp, *srcs, "-o", str(tmp_so), *link_args, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode < 0:  # the compiler was killed: an interrupt is the user's, not a fallback
            import signal

            if -proc.returncode == signal.SIGINT:
                raise KeyboardInterrupt
            raise RuntimeError(f"the C compiler was killed by signal {-proc.returncode} while building "
                               f"{name}: {' '.join(cmd)}")
        if proc.returncode != 0:
            raise CompilerUnavailable(f"compilation failed: {' '.join(cmd)}\n{proc.stderr[-2000:]}")
        # atomic publish, safe against concurrent builders: the checksum first, then the library
        digest = hashlib.sha256(tmp_so.read_bytes()).hexdigest()
        fd, staged_sum = tempfile.mkstemp(dir=out.parent, suffix=".sha256.tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(digest + "\n")
        os.replace(staged_sum, _checksum_path(out))
        fd, staged = tempfile.mkstemp(dir=out.parent, suffix=".so.tmp")
        os.close(fd)
        try:
            shutil.copyfile(tmp_so, staged)
            os.replace(staged, out)
        except OSError as exc:  # the entry became a directory, the disk filled: no temporary left behind
            for leftover in (staged, _checksum_path(out)):
                try:
                    os.unlink(leftover)
                except OSError:
                    pass
            raise CacheDirError(f"cannot publish {out.name} in the compile cache {out.parent}: "
                                f"{exc.strerror or exc}; free the entry or set RABBIT_HZD_CACHE to another "
                                "folder") from None


def load_functions(lib: Path, names: Sequence[str]) -> dict[str, ca.Function]:
    """Load compiled functions from a library as :func:`casadi.external`."""
    return {n: ca.external(n, str(lib)) for n in names}


class FastFunction:
    """Copy-free numeric evaluation of a :class:`casadi.Function` with numpy arrays.

    Inputs are copied into preallocated, Fortran-ordered float64 buffers bound to
    the function once; outputs are returned as fresh numpy arrays shaped like the
    function's outputs (vectors as 1-D).  The buffer object is kept alive on the
    instance (a dropped buffer makes calls silently do nothing).

    Parameters
    ----------
    f : casadi.Function
        Compiled (external) or SX function with dense inputs and outputs.
    fixed : mapping of input name -> array, optional
        Inputs bound once to a value (e.g. the ``body`` vector of a plant): they are copied into
        their buffers here and are not arguments of a call.
    """

    def __init__(self, f: ca.Function, fixed: Mapping[str, np.ndarray] | None = None) -> None:
        self.function = f
        self._in = self._dense(f, f.n_in(), f.sparsity_in, f.name_in, "input")
        self._out = self._dense(f, f.n_out(), f.sparsity_out, f.name_out, "output")
        self._buf, self._eval = f.buffer()
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a.reshape(-1, order="F")))  # type: ignore[call-arg,arg-type]
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a.reshape(-1, order="F")))  # type: ignore[call-arg,arg-type]
        fixed = dict(fixed or {})
        names = f.name_in()
        unknown = sorted(set(fixed) - set(names))
        if unknown:
            raise ValueError(f"{f.name()} has no input(s) {unknown}; its inputs: {names}")
        for name, value in fixed.items():
            buf = self._in[names.index(name)]
            arr = np.asarray(value, dtype=float)
            if arr.size != buf.size:
                raise ValueError(f"{f.name()}: fixed input '{name}' must have {buf.size} elements, "
                                 f"got shape {arr.shape}")
            buf[...] = arr.reshape(buf.shape, order="F")
        self._free = [i for i, n in enumerate(names) if n not in fixed]
        self._in_free = [self._in[i] for i in self._free]
        self._shapes_in = [a.shape for a in self._in]

    @staticmethod
    def _dense(f, n, sparsity, names, kind) -> list[np.ndarray]:
        """Fortran-ordered zero arrays for the (dense) ports of ``f``."""
        out = []
        for i in range(n):
            sp = sparsity(i)
            if not sp.is_dense():
                raise ValueError(f"{kind} {names(i)} of {f.name()} must be dense")
            out.append(np.zeros((sp.size1(), sp.size2()), order="F"))
        return out

    @property
    def name(self) -> str:
        """Name of the wrapped function."""
        return self.function.name()

    def __call__(self, *args: np.ndarray) -> Any:
        """Evaluate; returns one array or a tuple of arrays (one per output)."""
        if len(args) != len(self._in_free):
            names = [self.function.name_in(i) for i in self._free]
            raise TypeError(f"{self.name} takes {len(names)} arguments "
                            f"({', '.join(names)}), got {len(args)}")
        for i, a, buf in zip(self._free, args, self._in_free):
            arr = np.asarray(a, dtype=float)
            if arr.size != buf.size:
                raise ValueError(f"{self.name}: argument '{self.function.name_in(i)}' must have "
                                 f"{buf.size} elements (shape {buf.shape}), got shape {arr.shape}")
            buf[...] = arr.reshape(buf.shape, order="F")
        self._eval()
        outs = tuple(o[:, 0].copy() if o.shape[1] == 1 else o.copy() for o in self._out)
        return outs[0] if len(outs) == 1 else outs


def build_or_fallback(name: str, functions: Sequence[ca.Function], key: str,
                      extra_sources: Sequence[Path] = (), headers: Mapping[str, str] | None = None,
                      compile_args: Sequence[str] = (), link_args: Sequence[str] = (),
                      ) -> tuple[dict[str, ca.Function], Path | None]:
    """Compile ``functions`` (cached); on failure return the SX functions with a warning.

    Returns
    -------
    (dict, Path or None)
        Functions by name, and the library path (None when falling back).
    """
    try:
        lib = compile_library(name, functions, key, extra_sources, headers, compile_args, link_args)
    except CompilerUnavailable as exc:
        first = str(exc).splitlines()[0]
        warnings.warn(f"rabbit_hzd: {first}; using the (slower) CasADi SX virtual machine",
                      RuntimeWarning, stacklevel=3)
        return {f.name(): f for f in functions}, None
    names = [f.name() for f in functions]
    try:
        return load_functions(lib, names), lib
    except RuntimeError as exc:  # it passed its checksum but does not load (not a library of this machine)
        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        warnings.warn(f"rabbit_hzd: the cached library {lib.name} does not load ({first}); rebuilding it",
                      RuntimeWarning, stacklevel=3)
        for stale in (lib, _checksum_path(lib)):
            try:
                stale.unlink()
            except OSError:
                pass
        lib = compile_library(name, functions, key, extra_sources, headers, compile_args, link_args)
        return load_functions(lib, names), lib



_SHARED: dict[tuple, tuple[dict[str, ca.Function], Path | None]] = {}
_SHARED_LOCK = threading.Lock()


def shared_build(name: str, label: str, make_functions: Callable[[], Sequence[ca.Function]],
                 extra_sources: Sequence[Path] = (), headers: Callable[[], Mapping[str, str]] | None = None,
                 compile_args: Sequence[str] = (), link_args: Sequence[str] = (),
                 ) -> tuple[dict[str, ca.Function], Path | None]:
    """:func:`build_or_fallback` once per process for a library *structure*.

    ``label`` names the structure (e.g. a feedback law's ``structure_key()``): within one process
    the same label must mean the same code.  The first call derives the functions
    (``make_functions()``), generates and compiles (or loads) the library; later calls, e.g. for
    another plant, whose parameters are run-time inputs, return the loaded functions at once.
    The memo is keyed by the label, the compile switch, the compiler and the cache directory,
    so a test that changes ``$RABBIT_HZD_CACHE`` or ``$RABBIT_HZD_COMPILE`` gets its own build.
    It holds loaded libraries only (what they compute never depends on it).
    """
    key = (name, label, compilation_enabled(), compiler_path(), str(cache_dir()))
    with _SHARED_LOCK:
        hit = _SHARED.get(key)
    if hit is not None:
        return hit
    built = build_or_fallback(name, make_functions(), source_digest(name, label), extra_sources,
                              headers() if headers is not None else None, compile_args, link_args)
    with _SHARED_LOCK:
        return _SHARED.setdefault(key, built)
