"""The generators of the results pages: each module runs one set of experiments and writes its page.

=====================  ====================================  =================================
module                 writes                                thin wrapper (repository docs/)
=====================  ====================================  =================================
``baseline``           ``results.md`` (original IO, oracle)  ``scripts/baseline_experiments.py``
``rl_results``         ``rl_results.md``, ``rl_quality.json``  ``scripts/rl_experiments.py``
``ablation``           ``rl_ablation.json``                  ``scripts/rl_ablation.py``
``robustness``         ``robustness.md``, ``robustness/``    ``scripts/robustness_report.py``
``env_sweep``          ``rl_env.md``                         ``scripts/rl_env_sweep.py``
``figures``            ``figures/``                          ``scripts/make_figures.py``
=====================  ====================================  =================================

Each has ``main(argv)`` with a ``--docs DIR`` flag (default ``./docs``): the package itself never
assumes where a repository keeps its pages.  ``python -m rabbit_lab.experiments.baseline --docs
docs`` is the same as the wrapper from the repository's root.
"""

__all__: list[str] = []
