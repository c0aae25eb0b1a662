"""``python -m rabbit_lab``: the applications' command line (the same as ``python -m rabbit_hzd``)."""
import sys

__all__: list[str] = []

if __name__ == "__main__":
    from .cli import main

    sys.exit(main())
