"""``python -m bezier_gaits``: same as the ``bezier-gaits`` console script."""
import sys

from .cli import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
