"""C compiled once per source into the cache (``cache_dir``: ``$VARLOAD_CACHE`` by default).

The engine's two libraries (the Gauss-Seidel kernel, the Model Exchange container) are built
with ``cc`` on first use, named by the hash of their sources and flags, and written
atomically: parallel workers may race to build the same one.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


class CompileError(RuntimeError):
    """No C compiler, or the compiler refused the source."""


def cache_dir() -> Path:
    """Where the libraries go: ``$VARLOAD_CACHE``, else ``$XDG_CACHE_HOME/varload``, else
    ``~/.cache/varload``, as for the native units; with ``VARLOAD_CACHE=off`` (no cache of
    native units) the libraries still need a home: a folder of this user under the temp dir."""
    chosen = os.environ.get("VARLOAD_CACHE")
    if chosen is not None and chosen.strip().lower() in ("off", "0", "no", ""):
        return Path(tempfile.gettempdir()) / f"varload-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
    if chosen is not None:
        return Path(chosen)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "varload"


def compiled(name: str, sources, flags=(), libs=()) -> Path:
    """The shared library ``<name>-<hash>.so`` built from ``sources`` (the first is compiled,
    the others are its ``#include``\\ s and only enter the hash) with ``flags``.

    Raises
    ------
    CompileError
        No ``cc`` / ``gcc`` on PATH, or the compilation failed (its stderr in the message).
    """
    sources = [Path(s) for s in sources]
    key = b"".join(s.read_bytes() for s in sources) + " ".join(flags).encode()
    target = cache_dir() / f"{name}-{hashlib.sha256(key).hexdigest()[:16]}.so"
    if target.is_file():
        return target
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise CompileError(f"no C compiler (cc or gcc) to build {name}")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".so.tmp")
    os.close(fd)
    done = subprocess.run(
        [cc, *flags, "-shared", "-fPIC", "-o", tmp, str(sources[0]), *libs], capture_output=True, text=True
    )
    if done.returncode != 0:
        os.unlink(tmp)
        raise CompileError(f"compiling {sources[0].name} failed:\n{done.stderr[-3000:]}")
    os.replace(tmp, target)
    return target
