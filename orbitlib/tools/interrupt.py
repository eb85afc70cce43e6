"""Ctrl-C that always ends a computation, even inside CasADi (CVODES, IPOPT).

When SIGINT arrives while CasADi runs, CasADi's own signal check turns the ``KeyboardInterrupt`` into a failed
step: CVODES reports ``CV_RHSFUNC_FAIL`` and CasADi raises a ``RuntimeError`` (or IPOPT stops with a status), which
a Newton line search or a retry loop would take for an ordinary failure and go on. :func:`interruptible` counts the
SIGINTs that arrive while its block runs and raises ``KeyboardInterrupt`` at its end (or instead of the
``RuntimeError``), so the interrupt reaches the caller within one CasADi call.

The handler is installed on first use, in the main thread only, and chains to the handler it replaces (so
Jupyter's and Python's own handling are unchanged).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["interruptible", "interrupt_count"]

_count = 0
_installed = False


def _handler_chaining(previous):
    def handler(signum, frame):
        global _count
        _count += 1
        if callable(previous):
            previous(signum, frame)
        else:  # SIG_DFL / SIG_IGN / None: behave like Python's default
            raise KeyboardInterrupt

    return handler


def _install() -> None:
    global _installed
    if _installed or threading.current_thread() is not threading.main_thread():
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:  # a background job that ignores Ctrl-C: leave it so
        _installed = True
        return
    signal.signal(signal.SIGINT, _handler_chaining(previous))
    _installed = True


def interrupt_count() -> int:
    """Number of SIGINTs seen since the handler was installed.

    Returns
    -------
    int
        The count (0 before the first :func:`interruptible` block installs the handler).
    """
    return _count


@contextmanager
def interruptible():
    """Raise ``KeyboardInterrupt`` if Ctrl-C arrived while the block ran, also when CasADi swallowed it.

    Yields
    ------
    None
        Control passes to the ``with`` block.

    Raises
    ------
    KeyboardInterrupt
        At the end of the block, or instead of a ``RuntimeError`` raised in it, if a SIGINT arrived meanwhile.
    RuntimeError
        Re-raised unchanged if it was raised in the block without a SIGINT.
    """
    _install()
    start = _count
    try:
        yield
    except RuntimeError:
        if _count > start:
            raise KeyboardInterrupt from None
        raise
    if _count > start:
        raise KeyboardInterrupt
