"""Thin entry point of :mod:`rabbit_lab.experiments.sim_to_sim` on this repository's ``docs/`` (see there)."""
import sys
from pathlib import Path

from rabbit_lab.experiments.sim_to_sim import main

if __name__ == "__main__":
    sys.exit(main(["--docs", str(Path(__file__).resolve().parents[1] / "docs"), *sys.argv[1:]]))
