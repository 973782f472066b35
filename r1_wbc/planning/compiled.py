"""CasADi functions compiled to machine code once and kept on disk.

CasADi evaluates an ``SX`` function in its virtual machine; the same function written out as C by CasADi's code
generator and compiled with the system's C compiler runs about ten times faster (the goal solver's constraints and
their Jacobian: 2.7 ms → 0.21 ms on the machines of this project), but compiling it takes tens of seconds. So the
shared library is built once per function content (a hash of CasADi's serialization of it) under the cache folder
(``$XDG_CACHE_HOME/r1_wbc/casadi``, or ``~/.cache/r1_wbc/casadi``) and loaded from there afterwards.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

COMPILER_FLAGS = ("-O1", "-fPIC", "-shared")


def cache_folder() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "r1_wbc" / "casadi"


def library_path(function: ca.Function, folder: Path | None = None) -> Path:
    """Where the shared library of ``function`` is kept."""
    key = hashlib.sha256(function.serialize().encode()).hexdigest()[:20]
    return (folder or cache_folder()) / f"{function.name()}_{key}.so"


def compile_function(function: ca.Function, folder: Path | None = None) -> ca.Function:
    """``function`` from its shared library, built first if the cache has none (needs a C compiler: ``cc``)."""
    library = library_path(function, folder)
    if not library.exists():
        compiler = shutil.which("cc") or shutil.which("gcc")
        if compiler is None:
            raise RuntimeError("no C compiler (cc or gcc) on PATH to compile CasADi functions")
        library.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=library.parent) as scratch:
            source = f"{function.name()}.c"
            generator = ca.CodeGenerator(source)
            generator.add(function)
            generator.generate(scratch + os.sep)
            built = Path(scratch) / library.name
            subprocess.run([compiler, *COMPILER_FLAGS, str(Path(scratch) / source), "-o", str(built), "-lm"],
                           check=True, capture_output=True)
            os.replace(built, library)  # atomic: another process never loads a half-written library
    return ca.external(function.name(), str(library))
