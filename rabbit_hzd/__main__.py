"""Command line: ``python -m rabbit_hzd {demo,simulate}``."""
from __future__ import annotations

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
