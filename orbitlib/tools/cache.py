"""Disk cache for expensive results (table rows, cost maps, cases), keyed by exactly what a result depends on.

A cached function takes :func:`code_version` of its own module as an argument. That key hashes

* the code of every orbitlib module the computation can run: the module itself and, transitively, every orbitlib
  module it imports, at the top or inside a function (syntax trees without docstrings and comments, so editing
  prose does not recompute anything; ``orbitlib.tools``, which computes nothing, is left out);
* the data files those modules name (``data/*.csv``);
* the versions of Python, numpy, scipy and casadi,

so that editing, say, a plot colour in :mod:`orbitlib.paper.figures` leaves every cached table row valid, while a
change to the collocation code recomputes them. Together with the function's own arguments (hashed by joblib)
this is the whole key.

:func:`cached_call` computes a result once even when several processes (test workers, notebook kernels, the book's
parallel jobs) ask for it at the same time: the first computes it under a per-call file lock, the others wait and
load it.

Location: ``$ORBITLIB_CACHE`` if set (``off`` disables caching); else ``.cache/orbitlib`` in the project folder when
orbitlib runs from a source checkout; else the user cache directory (``platformdirs.user_cache_dir("orbitlib")``).
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import os
import platform
import re
from functools import lru_cache
from pathlib import Path

import joblib

__all__ = ["cache_dir", "cached_call", "code_version", "dependency_closure", "exclusive", "is_cached", "memory"]

_PACKAGE = "orbitlib"
_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _project_root() -> Path | None:
    """The source checkout that holds this package (a ``pyproject.toml`` naming orbitlib next to it), if any."""
    root = _PACKAGE_DIR.parent
    pyproject = root / "pyproject.toml"
    if pyproject.is_file() and re.search(r'^name\s*=\s*"orbitlib"', pyproject.read_text(), flags=re.M):
        return root
    return None


def cache_dir() -> Path | None:
    """The cache folder (``None`` when caching is off).

    Returns
    -------
    pathlib.Path or None
        ``$ORBITLIB_CACHE``, the project's ``.cache/orbitlib``, or the user cache directory.
    """
    env = os.environ.get("ORBITLIB_CACHE")
    if env and env.lower() in ("off", "0", "none", "false"):
        return None
    if env:
        return Path(env)
    root = _project_root()
    if root is not None:
        return root / ".cache" / "orbitlib"
    import platformdirs

    return Path(platformdirs.user_cache_dir("orbitlib"))


def _file_version(path: Path) -> tuple[Path, int, int]:
    """``(path, mtime_ns, size)``: the key under which a module file's parse and fingerprint are kept in a process."""
    st = path.stat()
    return path, st.st_mtime_ns, st.st_size


@lru_cache(maxsize=None)
def _parsed(path: Path, mtime_ns: int, size: int) -> ast.Module:
    """The syntax tree of a module file, parsed once per version of the file (:func:`_file_version`)."""
    return ast.parse(path.read_text())


@lru_cache(maxsize=None)
def _file_fingerprint(path: Path, mtime_ns: int, size: int) -> str:
    """:func:`_code_fingerprint` of a module file, once per version of the file (every key that includes it reuses it)."""
    return _code_fingerprint(path.read_text())


def _code_fingerprint(source: str) -> str:
    """The module's syntax tree without docstrings: edits to comments and docstrings do not invalidate the cache."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) \
                and isinstance(getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def module_file(name: str) -> Path | None:
    """The source file of the orbitlib module ``name`` (None for a module outside the package or not found)."""
    parts = name.split(".")
    if parts[0] != _PACKAGE:
        return None
    if len(parts) == 1:
        return _PACKAGE_DIR / "__init__.py"
    rel = Path(*parts[1:])
    for cand in (_PACKAGE_DIR / rel.with_suffix(".py"), _PACKAGE_DIR / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _is_package(name: str) -> bool:
    f = module_file(name)
    return f is not None and f.name == "__init__.py"


def _imports(name: str) -> set[str]:
    """The orbitlib modules that module ``name`` imports anywhere in its code (top level and inside functions)."""
    path = module_file(name)
    if path is None:
        return set()
    package = name if _is_package(name) else name.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(_parsed(*_file_version(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name == _PACKAGE or a.name.startswith(_PACKAGE + "."))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not (mod == _PACKAGE or mod.startswith(_PACKAGE + ".")):
                continue
            for alias in node.names:  # "from pkg import submodule" imports the submodule
                sub = f"{mod}.{alias.name}"
                out.add(sub if module_file(sub) is not None else mod)
    return {m for m in out if module_file(m) is not None}


@lru_cache(maxsize=None)
def dependency_closure(module: str) -> tuple[str, ...]:
    """Every orbitlib module that ``module`` imports, directly or indirectly, itself included (sorted).

    Parameters
    ----------
    module : str
        A dotted module name inside orbitlib, e.g. ``"orbitlib.paper.tables"``.

    Returns
    -------
    tuple of str
        The modules whose code a computation in ``module`` can run.
    """
    seen: set[str] = set()
    todo = [module]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(_imports(m) - seen)
    return tuple(sorted(seen))


def _data_files(path: Path) -> list[Path]:
    """Data files a module names in a string (``"data/...csv"``), relative to its own folder."""
    names = set(re.findall(r"""["'](data/[\w./-]+\.(?:csv|json))["']""", path.read_text()))
    return sorted(p for p in (path.parent / n for n in names) if p.is_file())


@lru_cache(maxsize=None)
def code_version(module: str = _PACKAGE) -> str:
    """The cache key of a computation in ``module``: its dependency closure's code and data, and the library versions.

    Parameters
    ----------
    module : str, optional
        The module that defines the cached computation (pass ``__name__``).

    Returns
    -------
    str
        A 16-hex-digit SHA-256 prefix.
    """
    import casadi
    import numpy
    import scipy

    h = hashlib.sha256()
    h.update(f"python {platform.python_version()} numpy {numpy.__version__} scipy {scipy.__version__} "
             f"casadi {casadi.__version__}".encode())
    for name in dependency_closure(module):
        if name.startswith(_PACKAGE + ".tools."):  # the cache, the parallel map and Ctrl-C handling compute nothing
            continue
        path = module_file(name)
        h.update(name.encode())
        h.update(_file_fingerprint(*_file_version(path)).encode())
        for data in _data_files(path):
            h.update(data.relative_to(_PACKAGE_DIR).as_posix().encode())
            h.update(data.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def memory() -> joblib.Memory:
    """The :class:`joblib.Memory` of :func:`cache_dir` (a no-op memory when caching is off).

    Returns
    -------
    joblib.Memory
        Use as ``memory().cache(fn)(*args, code_version(__name__))``.
    """
    path = cache_dir()
    return joblib.Memory(location=str(path) if path else None, verbose=0)


@contextlib.contextmanager
def exclusive(path: Path):
    """Hold an exclusive lock on the file ``path`` while the ``with`` block runs (other processes wait).

    POSIX ``flock``: released if the process dies; Ctrl-C interrupts the wait. Without ``fcntl`` (Windows) nothing is
    locked: concurrent callers may then compute the same result twice.

    Parameters
    ----------
    path : pathlib.Path
        The lock file (created with its folder if missing).

    Yields
    ------
    None
        While the lock is held.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def cached_call(fn, *args, ignore: tuple[str, ...] = ()):
    """``memory().cache(fn, ignore=ignore)(*args)``, computed at most once across concurrent processes.

    A call already in the cache is loaded. Otherwise the caller takes a lock named by the call (``fn`` and the
    arguments not in ``ignore``) in ``<cache_dir>/locks``, then loads the result if another process stored it
    meanwhile, or computes and stores it. With caching off, ``fn(*args)`` runs.

    Parameters
    ----------
    fn : callable
        A module-level function whose last argument is :func:`code_version` of its module.
    *args
        Its arguments, positionally.
    ignore : tuple of str, optional
        Names of arguments that do not change the result (worker counts, progress bars).

    Returns
    -------
    object
        ``fn(*args)``.
    """
    mem = memory()
    cached = mem.cache(fn, ignore=list(ignore))
    if mem.location is None or cached.check_call_in_cache(*args):
        return cached(*args)
    import inspect

    bound = inspect.signature(fn).bind(*args)
    key = joblib.hash((fn.__module__, fn.__qualname__,
                       {k: v for k, v in bound.arguments.items() if k not in ignore}))
    with exclusive(Path(mem.location) / "locks" / f"{key}.lock"):
        return cached(*args)


def is_cached(fn, *args, ignore: tuple[str, ...] = ()) -> bool:
    """Whether :func:`cached_call` with these arguments would load its result instead of computing it.

    Callers that dispatch many cached calls to worker processes load the stored ones in process (starting workers
    to load results costs more than loading them).

    Parameters
    ----------
    fn : callable
        As for :func:`cached_call`.
    *args
        Its arguments, positionally.
    ignore : tuple of str, optional
        As for :func:`cached_call`.

    Returns
    -------
    bool
        True if the result is stored (always False with caching off).
    """
    mem = memory()
    return mem.location is not None and mem.cache(fn, ignore=list(ignore)).check_call_in_cache(*args)

