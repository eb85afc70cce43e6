"""Disk cache for expensive results (tables, cost maps, laminations), keyed by their inputs and by orbitlib's code.

Results are stored with :class:`joblib.Memory` under ``$ORBITLIB_CACHE`` or, by default, ``.cache/orbitlib`` in the
project folder (next to the ``orbitlib`` package). Every cached function takes :func:`code_version` as an
argument, so any change to orbitlib's code (not to its docstrings or comments) recomputes. ``ORBITLIB_CACHE=off`` disables caching.
"""

from __future__ import annotations

import ast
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


def _code_fingerprint(source: str) -> str:
    """The module's syntax tree without docstrings: edits to comments and docstrings do not invalidate the cache."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


@lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 of orbitlib's code (syntax trees without docstrings) and data files: changes whenever the code does."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(_code_fingerprint(p.read_text()).encode())
    for p in sorted(root.rglob("*.csv")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def memory() -> joblib.Memory:
    """The :class:`joblib.Memory` of :func:`cache_dir` (a no-op memory when caching is off)."""
    path = cache_dir()
    return joblib.Memory(location=str(path) if path else None, verbose=0)
