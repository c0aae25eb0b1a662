"""The generators of the results pages: each module runs one set of experiments and writes its page.

==================  ===================================================  ===================================
module              writes                                               thin wrapper (repository docs/)
==================  ===================================================  ===================================
``baseline``        ``results.json`` -> ``results.md``                   ``scripts/baseline_experiments.py``
``rl_results``      ``rl_results.json`` -> ``.md``, ``rl_quality.json``  ``scripts/rl_experiments.py``
``controllers``     ``controllers.json`` -> ``.md``, ``controllers/``    ``scripts/controllers_report.py``
``plant_families``  ``plant_families.json`` -> ``.md``, its sweeps       ``scripts/plant_families_report.py``
``ablation``        ``rl_ablation.json``                                 ``scripts/rl_ablation.py``
``robustness``      ``robustness/sweep.csv`` -> ``robustness.md``        ``scripts/robustness_report.py``
``env_sweep``       ``rl_env.json`` -> ``rl_env.md``                     ``scripts/rl_env_sweep.py``
``figures``         ``figures/``                                         ``scripts/make_figures.py``
``mujoco_contact``  ``mujoco_contact.json`` -> ``.md``                   ``scripts/mujoco_contact_report.py``
``sim_to_sim``      ``sim_to_sim.json`` -> ``.md``                       ``scripts/sim_to_sim_report.py``
``qp_range``        ``qp_range.json`` -> ``.md``                         ``scripts/qp_range_report.py``
==================  ===================================================  ===================================

A page's numbers are data first: ``baseline``, ``rl_results``, ``controllers`` and ``env_sweep``
write JSON and render the Markdown from it (``--render`` re-renders the first three without
running; :mod:`rabbit_lab.pages`), ``robustness`` renders its sweep's CSV, and what checks the
documented numbers reads the data, never the Markdown.

Each has ``main(argv)`` with a ``--docs DIR`` flag (default ``./docs``): the package itself never
assumes where a repository keeps its pages.  ``python -m rabbit_lab.experiments.baseline --docs
docs`` is the same as the wrapper from the repository's root.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

__all__ = ["command_line"]


def command_line(main: Callable[..., int]) -> Callable[..., int]:
    """A generator's ``main(argv)`` as a command: a bad value (``ValueError``) or a file that cannot be read or
    written (``OSError``) ends it with one line on stderr and exit 2, Ctrl-C with exit 130, never a traceback."""
    @functools.wraps(main)
    def run(*args, **kwargs) -> int:
        try:
            return main(*args, **kwargs)
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        except OSError as exc:
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
            return 2
        except ValueError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            print(f"error: {first}", file=sys.stderr)
            return 2
    return run
