"""Shared timing helper of the benchmark scripts (medians, never wall time in tests)."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Median wall time of ``repeat`` calls of ``fn`` [s], and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere) and its number of CPUs."""
    import os
    import platform

    name = ""
    try:
        with open("/proc/cpuinfo") as f:
            name = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    return f"{name or platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"


def machine_line() -> str:
    """``machine: CPU, N CPUs; date UTC; Python, numpy``: the first line of every benchmark's output, so that a
    pasted table names the machine and the day it ran on (timings of one kind of machine differ up to 4x)."""
    import datetime
    import platform

    import numpy as np

    day = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return f"machine: {cpu_model()}; {day}; Python {platform.python_version()}, numpy {np.__version__}"
