"""``python -m rabbit_lab``: the applications' command line (the same as ``python -m rabbit_hzd``)."""
import sys

__all__: list[str] = []

if __name__ == "__main__":
    from .cli import main

    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's code, not a traceback
        print("interrupted", file=sys.stderr)
        sys.exit(130)
