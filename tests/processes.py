"""Helpers for tests that signal a subprocess at a stage it has reached, not after a wall-clock guess."""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["wait_for_cpu_seconds"]


def wait_for_cpu_seconds(pid: int, seconds: float, limit: float = 120.0) -> None:
    """Wait until process ``pid`` has used ``seconds`` of CPU time (however loaded the machine is).

    Parameters
    ----------
    pid : int
        The process.
    seconds : float
        CPU seconds (user + system) to wait for.
    limit : float, optional
        Wall-clock bound of the wait.
    """
    tick = os.sysconf("SC_CLK_TCK")
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        if (int(fields[11]) + int(fields[12])) / tick >= seconds:
            return
        time.sleep(0.01)
    raise AssertionError(f"the process did not use {seconds} s of CPU within {limit} s")
