"""Disk cache for expensive results (tables, cost maps, laminations), keyed by their inputs and by orbitlib's code.

Results are stored with :class:`joblib.Memory` under ``$ORBITLIB_CACHE`` or, by default, ``.cache/orbitlib`` in the
project folder (next to the ``orbitlib`` package). Every cached function takes :func:`code_version` as an
argument, so any change to orbitlib's source recomputes. ``ORBITLIB_CACHE=off`` disables caching.
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import joblib

__all__ = ["cache_dir", "code_version", "memory"]


def cache_dir() -> Path | None:
    """The cache folder (``None`` when caching is off)."""
    env = os.environ.get("ORBITLIB_CACHE")
    if env and env.lower() in ("off", "0", "none", "false"):
        return None
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1] / ".cache" / "orbitlib"


@lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 of orbitlib's Python sources and data files (changes whenever the code does)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(list(root.rglob("*.py")) + list(root.rglob("*.csv"))):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def memory() -> joblib.Memory:
    """The :class:`joblib.Memory` of :func:`cache_dir` (a no-op memory when caching is off)."""
    path = cache_dir()
    return joblib.Memory(location=str(path) if path else None, verbose=0)
