"""Thin entry point of :mod:`rabbit_lab.experiments.qp_range` on this repository's ``docs/`` (see there).

    python scripts/qp_range_report.py --help
"""
import sys
from pathlib import Path

from rabbit_lab.experiments.qp_range import main

if __name__ == "__main__":
    sys.exit(main(["--docs", str(Path(__file__).resolve().parents[1] / "docs"), *sys.argv[1:]]))
