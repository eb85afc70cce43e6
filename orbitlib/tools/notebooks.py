"""Execute the book's notebooks once, re-running only those whose inputs changed (``make notebooks``, ``make test``).

The notebooks in ``notebooks/`` are stored without outputs. :func:`execute_notebook` runs one with nbclient and
writes the executed copy (outputs included) to the book's ``book/notebooks/``, which Jupyter Book renders without
executing anything. The copy carries the key of its inputs in its metadata:

* the source of its code cells;
* :func:`orbitlib.tools.cache.code_version` of every orbitlib module its cells import (with their dependency
  closures: a notebook that imports only :mod:`orbitlib.paper.style` does not re-run when a figure changes);
* the versions of Python, numpy, scipy, casadi and matplotlib.

An up-to-date copy is not executed again; a copy whose code is unchanged but whose Markdown changed gets the new
Markdown and keeps its outputs. So ``make test`` (which executes the notebooks as tests) and ``make book`` share one
execution, and a rebuild re-executes only what changed. A notebook that fails leaves no copy behind.

Command line: ``python -m orbitlib.tools.notebooks --out book/notebooks [--jobs 2] notebooks/*.ipynb``.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from ..errors import NotebookError
from .cache import code_version, exclusive

__all__ = ["NotebookRun", "notebook_key", "execute_notebook", "execute_notebooks", "main"]

_META = "orbit_companion"


@dataclass(frozen=True)
class NotebookRun:
    """One notebook's outcome: where its executed copy is, whether it ran now, and how long it took."""

    source: Path
    output: Path
    key: str
    executed: bool
    seconds: float


#: Seconds one cell may run before it counts as hung. Notebook 08's table cell computes both tables' laminations
#: (several minutes on a quiet machine) and took more than 600 s in a CI run with the other test worker busy.
CELL_TIMEOUT = 1200


def _source(cell) -> str:
    src = cell["source"]
    return src if isinstance(src, str) else "".join(src)


def _code_cells(nb) -> list[str]:
    return [_source(c) for c in nb["cells"] if c["cell_type"] == "code"]


def _load(path: Path) -> dict:
    """A notebook file as plain JSON, for the up-to-date checks: importing nbformat (its validator loads jsonschema's
    format checkers) takes ~1.5 s, more than checking every notebook."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def _imported_modules(sources: list[str]) -> set[str]:
    out: set[str] = set()
    for src in sources:
        text = "\n".join(ln for ln in src.splitlines() if not ln.lstrip().startswith(("%", "!")))
        try:
            tree = ast.parse(text)
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                out.update(a.name for a in node.names if a.name.split(".")[0] == "orbitlib")
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "orbitlib":
                out.add(node.module)
                out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def notebook_key(path: Path) -> str:
    """The key of a notebook's inputs (code cells, the orbitlib code they import, library versions).

    Parameters
    ----------
    path : pathlib.Path
        The source notebook.

    Returns
    -------
    str
        A 16-hex-digit SHA-256 prefix.
    """
    import matplotlib

    from .cache import module_file

    code = _code_cells(_load(path))
    h = hashlib.sha256()
    h.update(f"matplotlib {matplotlib.__version__}".encode())
    for src in code:
        h.update(src.encode() + b"\0")
    for mod in sorted(m for m in _imported_modules(code) if module_file(m) is not None):
        h.update(f"{mod} {code_version(mod)}".encode())
    return h.hexdigest()[:16]


def _merge_markdown(src_nb, done_nb):
    """``src_nb`` with the outputs of ``done_nb`` (same code cells in the same order)."""
    import copy

    merged = copy.deepcopy(src_nb)
    done_code = [c for c in done_nb.cells if c.cell_type == "code"]
    for cell, old in zip((c for c in merged.cells if c.cell_type == "code"), done_code):
        cell.outputs, cell.execution_count = old.outputs, old.execution_count
    merged.metadata[_META] = done_nb.metadata.get(_META, {})
    return merged


def _write_atomically(nb, path: Path) -> None:
    import nbformat

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    nbformat.write(nb, str(tmp))
    os.replace(tmp, path)


def _error_outputs(nb) -> list[str]:
    """``cell k: ...`` for every error output of an executed notebook, and for every figure that did not render
    (a ``<Figure ...>`` display without an image: matplotlib failed in the display hook, e.g. on TeX it cannot
    parse, and the cell still "succeeded")."""
    found = []
    for k, cell in enumerate(nb.cells):
        for o in cell.get("outputs", []) if cell.cell_type == "code" else []:
            if o.get("output_type") == "error":
                found.append(f"cell {k}: {o.get('ename', '?')}: {str(o.get('evalue', '')).strip()[:300]}")
            data = o.get("data", {})
            if str(data.get("text/plain", "")).startswith("<Figure") and not any(m.startswith("image/")
                                                                                  for m in data):
                found.append(f"cell {k}: a figure did not render ({data['text/plain']}): check its labels' TeX")
    return found


def _reuse(source: Path, out_dir: Path) -> NotebookRun | None:
    """The up-to-date executed copy of ``source`` in ``out_dir`` as a :class:`NotebookRun` (``executed=False``; new
    Markdown merged in), or ``None`` for a missing or stale copy."""
    out = out_dir / source.name
    if not out.exists():
        return None
    try:
        src, done = _load(source), _load(out)
        meta = done.get("metadata", {}).get(_META, {})
        stale = meta.get("key") != notebook_key(source) or _code_cells(done) != _code_cells(src)
    except (OSError, ValueError, KeyError, TypeError):  # an unreadable copy is stale
        return None
    if stale:
        return None
    if [_source(c) for c in done["cells"]] != [_source(c) for c in src["cells"]]:
        import nbformat

        _write_atomically(_merge_markdown(nbformat.read(str(source), as_version=4),
                                          nbformat.read(str(out), as_version=4)), out)
    return NotebookRun(source, out, meta["key"], False, float(meta.get("seconds", 0.0)))


def execute_notebook(source, out_dir, *, timeout: int = CELL_TIMEOUT, force: bool = False) -> NotebookRun:
    """Execute ``source`` into ``out_dir`` unless an executed copy with the same key is there.

    Parameters
    ----------
    source : path-like
        The notebook (stored without outputs).
    out_dir : path-like
        Where the executed copy goes (``book/notebooks`` for the book).
    timeout : int, optional
        Seconds per cell.
    force : bool, optional
        Execute even if the copy is up to date.

    Returns
    -------
    NotebookRun
        The copy's path and whether it was executed now.

    Raises
    ------
    nbclient.exceptions.CellExecutionError
        A cell failed (the error and its traceback are in the message); no copy is left behind.
    NotebookError
        Every cell ran but an output is an error (a figure that failed to render in the display hook); no copy is
        left behind.

    Notes
    -----
    Processes that ask for the same notebook at once (``make test`` and ``make book`` run side by side, say) take turns
    on a lock in ``out_dir/.locks``: the first executes it, the others find the copy up to date.
    """
    source, out_dir = Path(source).resolve(), Path(out_dir)
    with exclusive(out_dir / ".locks" / f"{source.stem}.lock"):  # one execution when several processes ask at once
        run = None if force else _reuse(source, out_dir)
        return run if run is not None else _execute(source, out_dir, timeout)


KERNEL_START_ATTEMPTS = 3  # a kernel that dies before its first reply is started again, at most this often


def _execute(source: Path, out_dir: Path, timeout: int) -> NotebookRun:
    """Run ``source`` in a new kernel and write its executed copy to ``out_dir`` (no copy when it fails)."""
    import nbformat
    from nbclient import NotebookClient

    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / source.name
    key = notebook_key(source)
    out.unlink(missing_ok=True)  # a stale copy must not survive a failed run
    env_backend = os.environ.pop("MPLBACKEND", None)  # figures shown with plt.show() vanish under a forced backend
    t0 = time.perf_counter()
    try:
        for attempt in range(KERNEL_START_ATTEMPTS):
            src_nb = nbformat.read(str(source), as_version=4)
            try:
                NotebookClient(src_nb, timeout=timeout, kernel_name="python3",
                               resources={"metadata": {"path": str(source.parent)}}).execute()
                break
            except RuntimeError as exc:
                # the kernel did not start (a port chosen as free was taken before the kernel bound it, when two
                # kernels start at once): nothing of the notebook ran, so it is started again, a bounded number of
                # times
                if "Kernel died before replying to kernel_info" not in str(exc) or attempt + 1 == KERNEL_START_ATTEMPTS:
                    raise
    finally:
        if env_backend is not None:
            os.environ["MPLBACKEND"] = env_backend
    seconds = time.perf_counter() - t0
    errors = _error_outputs(src_nb)
    if errors:  # e.g. a figure that failed to render: the cell "succeeded", its output is an error
        raise NotebookError(f"{source.name}: the executed notebook holds error outputs although no cell failed:\n"
                            + "\n".join(errors))
    src_nb.metadata[_META] = {"key": key, "seconds": round(seconds, 2)}
    _write_atomically(src_nb, out)
    return NotebookRun(source, out, key, True, seconds)


def execute_notebooks(sources, out_dir, *, jobs: int = 2, timeout: int = CELL_TIMEOUT) -> list[NotebookRun]:
    """:func:`execute_notebook` for every source, ``jobs`` at a time; raises the first failure after all ran.

    Parameters
    ----------
    sources : iterable of path-like
        The notebooks.
    out_dir : path-like
        Where the executed copies go.
    jobs : int, optional
        Notebooks executed at once (each in its own kernel).
    timeout : int, optional
        Seconds per cell.

    Returns
    -------
    list of NotebookRun
        In the order of ``sources``.

    Raises
    ------
    NotebookError
        One or more notebooks failed (each with its error and traceback).
    """
    sources = [Path(s).resolve() for s in sources]
    results = [(_reuse(s, Path(out_dir)), None) for s in sources]  # up-to-date copies: no worker needed
    stale = [i for i, (run, _) in enumerate(results) if run is None]
    if stale:
        with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(stale)))) as pool:
            for i, res in zip(stale, pool.map(_run, [sources[i] for i in stale], [out_dir] * len(stale),
                                              [timeout] * len(stale))):
                results[i] = res
    errors = [(s, msg) for s, (_, msg) in zip(sources, results) if msg is not None]
    if errors:
        raise NotebookError("; ".join(f"{s.name} failed:\n{msg}" for s, msg in errors))
    return [run for run, _ in results]


def _run(source: Path, out_dir, timeout: int):
    """:func:`execute_notebook` in a worker process: ``(run, None)`` or ``(None, the error as text)``."""
    try:
        return execute_notebook(source, out_dir, timeout=timeout), None
    except Exception as exc:  # noqa: BLE001 - the error travels back as text (not every exception pickles)
        return None, f"{type(exc).__name__}: {exc}"


def main(argv=None) -> int:
    """Command line of :func:`execute_notebooks`; prints one line per notebook.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``): the notebooks, ``--out DIR`` (required), ``--jobs N`` (default 2)
        and ``--timeout SECONDS`` per cell (default 600).

    Returns
    -------
    int
        0 if every notebook is up to date or executed, 1 if one or more failed (the errors go to stderr).
    """
    parser = argparse.ArgumentParser(prog="python -m orbitlib.tools.notebooks", description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="+")
    parser.add_argument("--out", required=True, help="folder of the executed copies (book/notebooks)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--timeout", type=int, default=CELL_TIMEOUT)
    args = parser.parse_args(argv)
    try:
        runs = execute_notebooks(args.notebooks, args.out, jobs=args.jobs, timeout=args.timeout)
    except NotebookError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for r in runs:
        state = f"executed in {r.seconds:.1f} s" if r.executed else "up to date"
        print(f"notebook {r.source.name}: {state}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
