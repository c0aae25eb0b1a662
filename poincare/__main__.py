"""``python -m poincare``: a thin entry point into the applications' command line
(:func:`rabbit_lab.cli.poincare_main`, which adds ``--controller rl --policy NAME`` to
:mod:`poincare.cli`)."""
import sys

__all__: list[str] = []

if __name__ == "__main__":
    from rabbit_lab.cli import poincare_main

    try:
        sys.exit(poincare_main())
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's code, not a traceback
        print("interrupted", file=sys.stderr)
        sys.exit(130)
