"""Progress of long computations that reads well on a terminal and in a log.

On a terminal a tqdm bar (redrawn in place); anywhere else (a file, a pipe, ``make tables > log``, a notebook's
captured stderr) one line per finished item, ``<desc>: 3/12 done (4.2 s)``, and no carriage returns.
"""

from __future__ import annotations

import sys
import time
from typing import Iterable, Iterator, TextIO

__all__ = ["is_terminal", "progress"]


def is_terminal(stream) -> bool:
    """Whether ``stream`` is an interactive terminal (where a redrawn bar makes sense).

    Parameters
    ----------
    stream : object
        E.g. ``sys.stderr``.

    Returns
    -------
    bool
        True only for a stream whose ``isatty()`` says so.
    """
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress(iterable: Iterable, *, total: int | None = None, desc: str = "", enabled: bool = True,
             stream: TextIO | None = None) -> Iterator:
    """Iterate over ``iterable``, reporting each finished item.

    Parameters
    ----------
    iterable : iterable
        The items (each is reported once it has been yielded and the caller asks for the next one, or at the end).
    total : int, optional
        Number of items (default ``len(iterable)`` where it has one).
    desc : str, optional
        What is being computed.
    enabled : bool, optional
        False: report nothing.
    stream : object, optional
        Where to report (default ``sys.stderr``).

    Yields
    ------
    object
        The items of ``iterable``, unchanged.
    """
    stream = stream if stream is not None else sys.stderr
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)
    if not enabled:
        yield from iterable
        return
    if is_terminal(stream):
        from tqdm import tqdm

        yield from tqdm(iterable, total=total, desc=desc, leave=False, file=stream)
        return
    t0 = time.perf_counter()
    of = f"/{total}" if total is not None else ""
    for i, item in enumerate(iterable, 1):
        yield item
        print(f"{desc}: {i}{of} done ({time.perf_counter() - t0:.1f} s)", file=stream, flush=True)
