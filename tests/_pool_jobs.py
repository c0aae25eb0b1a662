"""A job for the process-pool tests: stdlib only, so that a spawned worker starts fast."""
import time
from pathlib import Path


def marker_job(folder: str, k: int) -> int:
    """Job ``k``: 0 fails at once, 1 takes a while, the others take a moment and write their marker file."""
    if k == 0:
        raise ValueError("job 0 fails")
    time.sleep(1.5 if k == 1 else 0.3)
    Path(folder, f"job{k}").write_text("ran")
    return k


def interrupted_job(folder: str, k: int) -> int:
    """Job ``k``: 0 is interrupted (SIGINT to its own process, as Ctrl-C sends to the process group), the
    others take a moment and write their marker file."""
    import os
    import signal

    if k == 0:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5)
    time.sleep(0.3)
    Path(folder, f"job{k}").write_text("ran")
    return k
