"""``python -m bezier_gaits``: same as the ``bezier-gaits`` console script."""
import sys

from .cli import main

__all__: list[str] = []

if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's code, not a traceback
        print("interrupted", file=sys.stderr)
        sys.exit(130)
