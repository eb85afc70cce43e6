"""Independent solves (table rows, cost-map points, cases) in parallel through joblib, with their progress reported.

Backends: joblib's process-based ones (``"loky"``, the default, ``"multiprocessing"``) on this machine, or a
``dask.distributed`` cluster (``backend="dask"``): the scheduler address comes from ``scheduler=`` or the environment
variable ``ORBITLIB_DASK_SCHEDULER`` (e.g. ``tcp://head-node:8786``); without one a ``LocalCluster`` of ``n_jobs``
worker processes is started for the call. Setting ``ORBITLIB_DASK_SCHEDULER`` alone sends every sweep to that
cluster. The solves call CasADi functions, which must not run in several threads of one process at once: start
dask workers with one thread each (``dask worker ADDRESS --nthreads 1``), and ``"threading"`` is refused with an
:class:`~orbitlib.errors.InvalidSettingsError` instead of crashing the interpreter.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Callable, Iterable

from ..errors import InvalidSettingsError

__all__ = ["parallel_map", "DASK_SCHEDULER_ENV"]

#: Environment variable with the address of a dask scheduler that every sweep uses.
DASK_SCHEDULER_ENV = "ORBITLIB_DASK_SCHEDULER"


@contextmanager
def _dask_client(scheduler: str | None, n_jobs: int):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=max(1, n_jobs), threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        yield client


def parallel_map(fn: Callable, args: Iterable[tuple], *, n_jobs: int = 2, backend: str | None = None,
                 scheduler: str | None = None, desc: str = "", progress: bool = True,
                 in_process: Callable | None = None) -> list:
    """``[fn(*a) for a in args]`` evaluated by joblib workers, in order.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled by reference).
    args : iterable of tuple
        The argument tuples.
    n_jobs : int, optional
        Worker processes (loky, multiprocessing, a local dask cluster).
    backend : str, optional
        ``"loky"`` (default), ``"multiprocessing"`` or ``"dask"``; ``"dask"`` is implied when ``scheduler`` or
        ``ORBITLIB_DASK_SCHEDULER`` is set.
    scheduler : str, optional
        Address of a running dask scheduler.
    desc : str, optional
        Label of the progress bar.
    progress : bool, optional
        Report progress (:func:`orbitlib.tools.progress.progress`: a bar on a terminal, one line per finished item
        elsewhere; live with loky, other backends report at the end).
    in_process : callable, optional
        ``in_process(*a)`` true: ``fn(*a)`` runs in this process, not in a worker (e.g. a result already in the disk
        cache, :func:`orbitlib.tools.cache.is_cached`: starting workers to load results costs more than loading them).
        No worker starts when every argument runs here.

    Returns
    -------
    list
        The results, in the order of ``args``.

    Raises
    ------
    InvalidSettingsError
        ``backend="threading"`` (CasADi is not thread-safe) or an unknown backend.
    """
    from joblib import Parallel, delayed, parallel_config

    from .progress import progress as report

    scheduler = scheduler or os.environ.get(DASK_SCHEDULER_ENV) or None
    backend = backend or ("dask" if scheduler else "loky")
    if backend == "threading":
        raise InvalidSettingsError("backend='threading' is not supported: CasADi functions must not be called from "
                                   "several threads at once; use a process-based backend ('loky', 'multiprocessing', "
                                   "'dask')")
    if backend not in ("loky", "multiprocessing", "dask"):
        raise InvalidSettingsError(f"unknown backend {backend!r}: use 'loky', 'multiprocessing' or 'dask'")
    args = list(args)
    here = [in_process is not None and bool(in_process(*a)) for a in args]
    remote = [a for a, h in zip(args, here) if not h]
    bar = dict(total=len(remote), desc=desc, enabled=progress)  # a bar on a terminal, one line per item elsewhere
    if not remote:
        results = []
    elif backend == "dask":
        with _dask_client(scheduler, n_jobs), parallel_config(backend="dask"):
            results = list(report(Parallel(return_as="list")(delayed(fn)(*a) for a in remote), **bar))
    else:
        ret = "generator" if backend == "loky" else "list"  # multiprocessing returns all results at the end
        with parallel_config(backend=backend, n_jobs=n_jobs):
            results = list(report(Parallel(return_as=ret)(delayed(fn)(*a) for a in remote), **bar))
    done = iter(results)
    return [fn(*a) if h else next(done) for a, h in zip(args, here)]
