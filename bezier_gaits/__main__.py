"""``python -m bezier_gaits``: same as the ``bezier-gaits`` console script."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
