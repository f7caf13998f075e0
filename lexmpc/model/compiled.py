"""Compiled model numerics: CasADi functions turned into generated C once, cached on disk.

:func:`compile_library` takes ``casadi.Function`` objects. Where a C compiler exists they are
generated as one C file (``casadi.CodeGenerator``), compiled into a shared library and loaded back
(``casadi.external``); the library is cached under :func:`cache_dir`, keyed by a hash of the
functions' serialized forms (their structure and every constant in them) and CasADi's version, so a
second run loads it in milliseconds. Without a compiler (or when compiling fails) CasADi's virtual
machine evaluates the same functions; the backend returned ("c" or "vm") says which one runs, and
the MPC records it in ``summary.json``. :class:`FastCall` calls a function through preallocated
buffers (well under a microsecond of overhead against about 20 us for a plain call).

On an x86-64 processor that reports AVX2 the portable build adds ``-mavx2 -ffp-contract=off``
(:func:`portable_flags`): the VEX encoding and wider registers, but no fused multiply-add (the FMA
instructions stay off and contraction is forbidden), so every operation rounds as in the plain ``-O2``
build and the results are the same bit for bit, at about 0.8 of the time of the Panda's rollouts and
RK4 Jacobians (``python scripts/native_build_bench.py --against plain``).

``LEXMPC_NATIVE=1`` compiles for the processor the code runs on (``-O3 -march=native``; on the
Panda's horizon the RK4 Jacobians took about 0.8 and the rollouts about 0.65 of their time at plain
``-O2``, ``python scripts/native_build_bench.py``). It is not the default: its fused multiply-adds round
differently, and the chaotic closed loops of the case study amplify that into other figures than the
documented ones (the paper's claims among them). The key then also holds the processor's model and
instruction-set flags, so a cache shared between machines builds one library per kind of processor;
where the compiler refuses the native flags the portable build is used.

Environment: ``LEXMPC_CACHE`` moves the cache (default ``~/.cache/lexmpc``); ``LEXMPC_COMPILE=0``
forces the virtual machine; ``LEXMPC_NATIVE=1`` compiles for this processor; ``CC`` names the
compiler (default ``cc``).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import platform
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .symbolic import require_casadi

log = logging.getLogger("lexmpc")

#: the compiler's flags (portable): -O2 compiles the case study's functions in about a second
CFLAGS = ("-O2", "-fPIC", "-shared")
#: added to CFLAGS where the processor has AVX2 (module docstring): IEEE rounding as in CFLAGS' build
AVX2_FLAGS = ("-mavx2", "-ffp-contract=off")
#: the flags for this machine's processor, with ``LEXMPC_NATIVE=1`` (module docstring); the Panda's
#: horizon builds in about 26 s with them against 24 s at -O2
NATIVE_CFLAGS = ("-O3", "-march=native", "-fPIC", "-shared")


def native() -> bool:
    """Compile for this machine's processor (``LEXMPC_NATIVE=1``)."""
    return os.environ.get("LEXMPC_NATIVE", "0").strip() in ("1", "true", "yes")


@functools.cache
def processor() -> str:
    """The processor's model and instruction-set flags (Linux: /proc/cpuinfo), else what ``platform`` knows."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        keep = {"model name", "flags", "Features", "CPU part"}
        found = sorted({line.strip() for line in lines if line.split(":")[0].strip() in keep})
        if found:
            return "\n".join(found)
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def has_avx2() -> bool:
    """Whether the processor is x86-64 and reports AVX2 (Linux's /proc/cpuinfo; elsewhere False)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    return re.search(r"^flags\s*:.*\bavx2\b", processor(), re.MULTILINE) is not None


def portable_flags() -> tuple[str, ...]:
    """The default build's flags: CFLAGS, with AVX2_FLAGS where the processor has AVX2."""
    return (*CFLAGS[:1], *AVX2_FLAGS, *CFLAGS[1:]) if has_avx2() else CFLAGS


def build_flags() -> tuple[str, ...]:
    """The flags a library is built with here: NATIVE_CFLAGS with ``LEXMPC_NATIVE=1``, else portable_flags()."""
    return NATIVE_CFLAGS if native() else portable_flags()


def cache_dir() -> Path:
    """Where generated libraries are kept: ``$LEXMPC_CACHE/casadi`` or ``~/.cache/lexmpc/casadi``."""
    root = os.environ.get("LEXMPC_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "lexmpc")
    return Path(root) / "casadi"


def compiler() -> str | None:
    """The C compiler to use, or None when there is none (or ``LEXMPC_COMPILE=0``)."""
    if os.environ.get("LEXMPC_COMPILE", "1").strip() in ("0", "false", "no"):
        return None
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def compile_library(fns: list[Any], name: str,
                    compile_c: bool | None = None) -> tuple[dict[str, Any], str, str, Path | None]:
    """Several CasADi functions generated into one C library (one compiler call), cached on disk.

    Returns:
        ``({function name: callable}, backend, reason, library)`` with backend "c" or "vm", the reason
        for the virtual machine ("" when compiled) and the library's path (None on the virtual machine;
        its functions keep their names, with the entry points ``f_work``, ``f_checkout``, ... of
        CasADi's generated code).
    """
    ca = require_casadi()
    name = re.sub(r"\W", "_", name)
    cc = compiler() if compile_c is not False else None
    if cc is None:
        reason = "no C compiler found" if compile_c is not False else "compilation switched off"
        return {f.name(): f for f in fns}, "vm", reason, None
    flags = build_flags()
    try:
        digest = hashlib.sha256(ca.__version__.encode())
        digest.update(" ".join(flags).encode())
        if flags is NATIVE_CFLAGS:
            digest.update(processor().encode())
        for f in fns:
            s = f.serialize()
            digest.update(s.encode() if isinstance(s, str) else s)
        key = digest.hexdigest()[:24]
        folder = cache_dir()
        lib = folder / f"{name}_{key}.so"
        if not lib.exists():
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = f"{name}_{key}.c"
                cg = ca.CodeGenerator(src, {"with_header": False})
                for f in fns:
                    cg.add(f)
                cg.generate(tmp + os.sep)
                built = Path(tmp) / lib.name
                _build(cc, flags, os.path.join(tmp, src), built)
                os.replace(built, lib)
        return {f.name(): ca.external(f.name(), str(lib)) for f in fns}, "c", "", lib
    except Exception as exc:           # the virtual machine always works
        reason = f"compiling {name} failed ({type(exc).__name__}: {exc})"
        log.warning("%s; using CasADi's virtual machine", reason)
        return {f.name(): f for f in fns}, "vm", reason, None


def compile_source(source: Path, name: str, include_dirs: tuple[Path, ...] = (), link: tuple[str, ...] = (),
                   depends: tuple[Path, ...] = ()) -> Path:
    """A C file of ours compiled into a shared library, linked with ``link`` (``-L``/``-l``/rpath
    arguments), cached like :func:`compile_library` under a key of the source's text, the flags, the
    link arguments and the bytes of the files in ``depends`` (the headers and library it is built
    against: another version of them builds the library again).

    Returns:
        The library's path (load it with ``ctypes.CDLL``).

    Raises:
        RuntimeError: without a C compiler; ``subprocess.CalledProcessError`` when compiling fails.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (or LEXMPC_COMPILE=0)")
    name = re.sub(r"\W", "_", name)
    flags = build_flags()
    text = source.read_text()
    digest = hashlib.sha256(" ".join((*flags, *link, *map(str, include_dirs))).encode())
    digest.update(text.encode())
    for f in depends:
        digest.update(f.read_bytes())
    if flags is NATIVE_CFLAGS:
        digest.update(processor().encode())
    folder = cache_dir()
    lib = folder / f"{name}_{digest.hexdigest()[:24]}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        ours = Path(tmp) / source.name
        ours.write_text(text)
        built = Path(tmp) / lib.name
        _build(cc, flags, str(ours), built, (*(f"-I{d}" for d in include_dirs), *link))
        os.replace(built, lib)
    return lib


def _build(cc: str, flags: tuple[str, ...], src: str, out: Path, extra: tuple[str, ...] = ()) -> None:
    """Compile ``src`` into the shared library ``out`` (``extra``: include and link arguments); flags the
    compiler refuses (native, AVX2) give way to the plain CFLAGS.
    """
    try:
        subprocess.run([cc, *flags, src, "-o", str(out), *extra, "-lm"], check=True, capture_output=True,
                       timeout=900)
    except subprocess.CalledProcessError as exc:
        if flags == CFLAGS:
            raise
        log.info("the compiler refused %s (%s); compiling with %s", " ".join(flags),
                 exc.stderr.decode(errors="replace").strip()[:200], " ".join(CFLAGS))
        subprocess.run([cc, *CFLAGS, src, "-o", str(out), *extra, "-lm"], check=True, capture_output=True,
                       timeout=900)


class FastCall:
    """A CasADi function called through its buffers: preallocated numpy arrays, no conversions.

    A plain call converts every argument to a CasADi matrix and back (about 20 us); through
    ``Function.buffer`` it costs well under a microsecond. Arguments and results are flat
    column-major (Fortran order) arrays of the function's dense inputs and outputs: a numpy array X
    of shape (N, nx) in C order is a CasADi (nx, N) matrix as it is. Outputs must be dense
    (``casadi.densify``).
    """

    def __init__(self, fn: Any):
        for i in range(fn.n_out()):
            if fn.nnz_out(i) != fn.numel_out(i):
                raise ValueError(f"{fn.name()}: output {i} is sparse; densify it")
        self.name = fn.name()
        self._buf, self._eval = fn.buffer()
        self._in = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, a.data)
        for i, a in enumerate(self._out):
            self._buf.set_res(i, a.data)

    def __call__(self, *args: Any) -> list[np.ndarray]:
        """The results (copies) of the function at ``args`` (flat column-major, one per input)."""
        for a, v in zip(self._in, args):
            a[:] = np.ravel(v)
        self._eval()
        return [o.copy() for o in self._out]
