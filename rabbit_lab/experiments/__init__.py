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
==================  ===================================================  ===================================

A page's numbers are data first: ``baseline``, ``rl_results``, ``controllers`` and ``env_sweep``
write JSON and render the Markdown from it (``--render`` re-renders the first three without
running; :mod:`rabbit_lab.pages`), ``robustness`` renders its sweep's CSV, and what checks the
documented numbers reads the data, never the Markdown.

Each has ``main(argv)`` with a ``--docs DIR`` flag (default ``./docs``): the package itself never
assumes where a repository keeps its pages.  ``python -m rabbit_lab.experiments.baseline --docs
docs`` is the same as the wrapper from the repository's root.
"""

__all__: list[str] = []
