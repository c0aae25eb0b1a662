"""``python -m rabbit_hzd {demo,simulate,animate,sweep,cache}``: a thin entry point into the
applications' command line (:mod:`rabbit_lab.cli`).

This is the one module of the core that imports upward: the core itself (every other module
of :mod:`rabbit_hzd`) imports none of :mod:`rl`, :mod:`poincare`, :mod:`rabbit_lab` or Ray.
The core's own command line, without the RL-enhanced controller, is :mod:`rabbit_hzd.cli`.
"""
from __future__ import annotations

import sys

__all__: list[str] = []

if __name__ == "__main__":
    from rabbit_lab.cli import main

    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's code, not a traceback
        print("interrupted", file=sys.stderr)
        sys.exit(130)
