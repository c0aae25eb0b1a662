"""Worker processes that end with their parent.

A pool worker (training seeds, sweeps, family measurements) whose parent is killed (SIGKILL, a
closed terminal) would otherwise live on, holding its memory and writing into directories another
run may resume.  :func:`die_with_parent` asks the Linux kernel to send the worker SIGTERM when its
parent thread ends (``prctl(PR_SET_PDEATHSIG)``), and checks that the parent is still there.
:func:`address_problem` checks that a cluster head answers before a client retries it for minutes.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

__all__ = ["die_with_parent", "PR_SET_PDEATHSIG", "address_problem"]

PR_SET_PDEATHSIG = 1
"""The prctl option: the signal this process gets when its parent dies (linux/prctl.h)."""


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Make this process receive ``sig`` when its parent exits (Linux; elsewhere a no-op).

    Call it first thing in a pool worker (a ``ProcessPoolExecutor`` or ``multiprocessing.Pool``
    initializer).  Returns True when the kernel took the request.  If the parent died before the
    call (the worker was re-parented already), the worker exits at once.
    """
    if not sys.platform.startswith("linux"):
        return False
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        ok = libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
    if parent == 1 or os.getppid() != parent:  # the parent is gone already
        os._exit(1)
    return ok


def address_problem(address: str, timeout: float = 5.0) -> str | None:
    """Why a cluster head at ``address`` (``host:port``, ``ray://host:port``) cannot be reached in
    ``timeout`` seconds, or None (also for ``auto`` and ``local``, which name no host): checked before
    a client library starts retrying a wrong address for minutes."""
    import socket

    text = address.strip()
    if text in ("", "auto", "local"):
        return None
    if "://" in text:
        text = text.split("://", 1)[1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return f"{address!r} is not host:port (e.g. 10.0.0.5:6379)"
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return None
    except OSError as exc:
        return f"cannot reach {host}:{port} within {timeout:g} s ({exc.strerror or exc})"
