"""numba compilation for the simulator kernels, with an on-disk cache that cannot go stale.

numba's ``cache=True`` keys a cached function on its *own* source file's timestamp only: a
kernel that calls a jitted function or reads a constant from another file keeps its old machine
code when only that other file changes (a ``git pull`` that touches ``vehicle_fc.py`` alone
would fly the old controller). So :func:`jit` hashes every kernel source file and, when the
hash differs from the one recorded next to the cache, deletes this package's cached kernels
before anything can be loaded from them.

If no cache directory is writable (read-only install), the kernels are compiled in memory on
every start instead (a few seconds), never an error.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba
from numba.core.caching import NullCache

F = TypeVar("F", bound=Callable[..., Any])

_PKG_DIR = Path(__file__).resolve().parent
# Every file whose source ends up inside a cached kernel (directly or through a call/constant).
KERNEL_SOURCES = ("_jit.py", "layout.py", "dynamics.py", "sensors.py", "vehicle_fc.py", "kernel.py")
_STAMP_NAME = "sim_backend_kernels.stamp"

_registry: list[Any] = []
_checked_paths: set[str] = set()
_digest: str | None = None


def _in_tree_cache_writable() -> bool:
    cache_dir = _PKG_DIR / "__pycache__"
    try:
        cache_dir.mkdir(exist_ok=True)
        probe = cache_dir / f".numba_probe_{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return False
    return True


# An explicit NUMBA_CACHE_DIR is the user's choice and numba honours it first.
_CACHE_ENABLED = bool(os.environ.get("NUMBA_CACHE_DIR")) or _in_tree_cache_writable()


def jit(fn: F) -> F:
    """``numba.njit(cache=True)`` when a cache location is usable, plain ``njit`` otherwise.

    The first time a cache directory is seen, stale kernels in it are removed (:func:`_refresh`),
    which happens at import, before any kernel can be called."""
    disp: Any
    if _CACHE_ENABLED:
        try:
            disp = numba.njit(cache=True)(fn)
        except RuntimeError:  # numba: "cannot cache function ...: no locator available"
            disp = numba.njit(fn)
    else:
        disp = numba.njit(fn)
    _registry.append(disp)
    path = getattr(getattr(disp, "_cache", None), "_cache_path", None)
    if isinstance(path, str) and path not in _checked_paths:
        _checked_paths.add(path)
        _refresh(Path(path))
    return disp  # type: ignore[no-any-return]  # a Dispatcher, called like ``fn``


def sources_hash() -> str:
    """Hash of every kernel source file and the numba version."""
    global _digest
    if _digest is None:
        h = hashlib.sha256()
        for name in KERNEL_SOURCES:
            h.update(name.encode())
            h.update((_PKG_DIR / name).read_bytes())
        h.update(numba.__version__.encode())
        _digest = h.hexdigest()
    return _digest


def _refresh(path: Path) -> None:
    """Delete this package's cached kernels in ``path`` unless they were built from these sources."""
    global _CACHE_ENABLED
    digest = sources_hash()
    stems = tuple(Path(n).stem for n in KERNEL_SOURCES)
    stamp = path / _STAMP_NAME
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return
        path.mkdir(parents=True, exist_ok=True)
        for entry in path.iterdir():
            if entry.suffix in (".nbi", ".nbc") and entry.name.split(".", 1)[0] in stems:
                entry.unlink(missing_ok=True)
        stamp.write_text(digest)
    except OSError as exc:
        # Cannot clean the cache: stop using it (compiling afresh is correct, only slower).
        warnings.warn(f"sim_backend: numba cache at {path} unusable ({exc})", RuntimeWarning, stacklevel=3)
        _CACHE_ENABLED = False
        for disp in _registry:
            disp._cache = NullCache()
