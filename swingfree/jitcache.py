"""CasADi Functions compiled to C once and kept on disk, and the announcement of each compile.

Every compiled library of the package (the planner's block derivatives, the
closed loop's period model, the simulator's integrator right-hand sides) lives
in one cache folder (``cache_dir``), named by a hash of the CasADi version, the
compiler flags and the serialised Functions, so that a second process only
loads it (a few milliseconds). A compile is slow (seconds to minutes), so each
one announces itself on stderr, once: what is compiled, why, roughly how long
it will take and where it goes, then the elapsed time every few seconds while
the compiler runs; a run that finds everything in the cache prints nothing.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import casadi as ca

from .errors import SwingfreeError

#: compiler flags of the libraries
CFLAGS = ("-O1", "-fPIC", "-shared")
#: compile rate of generated C with ``CFLAGS`` [bytes/s], for the announced estimate: measured on this
#: project's 2-core machine with the simulator's equations (42 kB of C in 0.5 s with gcc, under load); rough
COMPILE_RATE = 80e3
PROGRESS_EVERY = 10.0  #: seconds between two progress lines of a running compile


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$SWINGFREE_CACHE`` or ``~/.cache/swingfree``.

    A folder in the system's temporary directory when that one cannot be written.
    """
    path = Path(os.environ.get("SWINGFREE_CACHE", Path.home() / ".cache" / "swingfree"))
    try:
        path.mkdir(parents=True, exist_ok=True)
        if os.access(path, os.W_OK):
            return path
    except OSError:
        pass
    fallback = Path(tempfile.gettempdir()) / "swingfree-cache"
    fallback.mkdir(parents=True, exist_ok=True)
    return fallback


def compiler() -> str | None:
    """The C compiler (``$CC``, gcc or cc) on the PATH, or None."""
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


def announce(message: str, stream=None) -> None:
    """One line on stderr (or ``stream``), prefixed ``swingfree:``, flushed at once."""
    stream = sys.stderr if stream is None else stream
    print(f"swingfree: {message}", file=stream, flush=True)


def estimate_seconds(c_bytes: int) -> float:
    """A rough compile time [s] of ``c_bytes`` of generated C (``COMPILE_RATE``)."""
    return c_bytes / COMPILE_RATE


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


def compile_library(functions: list[ca.Function], target: Path, what: str, why: str = "not in the cache yet",
                    stream=None) -> None:
    """Generate C for ``functions`` and compile it to the shared library ``target`` (atomic), announcing it.

    Parameters
    ----------
    functions : list of casadi.Function
        Exported under their own names.
    target : Path
        The library to write.
    what : str
        What is compiled, for the announcement (e.g. "the planner's derivatives").
    why : str
        Why it is compiled now.
    stream : file, optional
        Where the announcement goes (default stderr).
    """
    cc = compiler()
    if cc is None:
        raise SwingfreeError("no C compiler found (set CC or install gcc), or run without compiled functions")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        cg = ca.CodeGenerator("blocks.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        source = Path(tmp) / "blocks.c"
        size = source.stat().st_size
        code = f"{size / 1e6:.1f} MB" if size >= 1e6 else f"{size / 1e3:.0f} kB"
        announce(f"compiling {what} to C ({code} of code, {why}); about "
                 f"{_duration(estimate_seconds(size))}, once: cached in {target}", stream)
        out = Path(tmp) / target.name
        done = threading.Event()
        ticker = threading.Thread(target=_progress, args=(done, t0, what, stream), daemon=True)
        ticker.start()
        try:
            run = subprocess.run([cc, *CFLAGS, str(source), "-o", str(out), "-lm"],
                                 capture_output=True, text=True, check=False)
        finally:
            done.set()
            ticker.join()
        if run.returncode != 0:
            raise SwingfreeError(f"compiling {what} failed: {run.stderr.strip()[:500]}")
        os.replace(out, target)
    announce(f"compiled {what} in {time.perf_counter() - t0:.1f} s", stream)


def _progress(done: threading.Event, t0: float, what: str, stream) -> None:
    """Every ``PROGRESS_EVERY`` seconds until ``done``: the elapsed time of the running compile."""
    while not done.wait(PROGRESS_EVERY):
        announce(f"  ... still compiling {what} ({time.perf_counter() - t0:.0f} s)", stream)


def library_key(functions: list[ca.Function]) -> str:
    """Hash of the CasADi version, ``CFLAGS`` and the serialised ``functions`` (20 hex digits)."""
    h = hashlib.sha256(ca.__version__.encode() + " ".join(CFLAGS).encode())
    for f in functions:
        h.update(f.serialize().encode())
    return h.hexdigest()[:20]


def compiled_functions(functions: list[ca.Function], compiled: bool, what: str | None = None,
                       prefix: str = "functions", external_options: dict | None = None) -> list[ca.Function]:
    """``functions`` (SX) compiled to one C library, cached on disk by their hash, or as they are.

    Parameters
    ----------
    functions : list of casadi.Function
    compiled : bool
        False: return ``functions`` unchanged (CasADi's virtual machine, the same numbers).
    what : str, optional
        What they are, for the announcement of a compile (default: their names).
    prefix : str
        File name prefix of the library in ``cache_dir``.
    external_options : dict, optional
        Options of ``casadi.external`` (e.g. ``{"enable_fd": True}`` for an integrator's right-hand side).

    A damaged library is compiled again once.
    """
    if not compiled:
        return list(functions)
    lib = cache_dir() / f"{prefix}_{library_key(functions)}.so"
    what = what or ", ".join(f.name() for f in functions)
    why = "not in the cache yet"
    for attempt in range(2):
        if not lib.exists():
            compile_library(list(functions), lib, what, why)
        try:
            return [ca.external(f.name(), str(lib), dict(external_options or {})) for f in functions]
        except RuntimeError:  # a damaged cached library
            if attempt:
                raise
            lib.unlink()
            why = "the cached library was damaged"
    raise AssertionError("unreachable")
