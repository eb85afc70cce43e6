"""Independent solves (table rows, cost-map points) in parallel through joblib, with a tqdm progress bar.

Only process-based joblib backends are accepted (``"loky"``, the default, ``"multiprocessing"``, or a registered
``"dask"``/``"ray"`` backend): the solves call CasADi functions, which must not be called from several threads
at once, so ``"threading"`` raises a :class:`ValueError` instead of crashing the interpreter.
"""

from __future__ import annotations

from typing import Callable, Iterable

__all__ = ["parallel_map"]


def parallel_map(fn: Callable, args: Iterable[tuple], *, n_jobs: int = 2, backend: str | None = None,
                 desc: str = "", progress: bool = True) -> list:
    """``[fn(*a) for a in args]`` evaluated by joblib workers, in order; live progress with loky."""
    from joblib import Parallel, delayed, parallel_config
    from tqdm import tqdm

    if backend == "threading":
        raise ValueError("backend='threading' is not supported: CasADi functions must not be called from several "
                         "threads at once; use a process-based backend ('loky', 'multiprocessing', dask, ray)")
    args = list(args)
    ret = "generator" if (backend or "loky") == "loky" else "list"  # other backends return all results at the end
    with parallel_config(backend=backend or "loky", n_jobs=n_jobs):
        gen = Parallel(return_as=ret)(delayed(fn)(*a) for a in args)
        return list(tqdm(gen, total=len(args), desc=desc, disable=not progress, leave=False))
