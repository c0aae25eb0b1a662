"""The applications: what uses the physics core, the optimizer, Poincare analysis and RL together.

Layers run one way: :mod:`rabbit_hzd` (the physics core) -> :mod:`bezier_gaits` ->
:mod:`poincare`, :mod:`rl` -> :mod:`rabbit_lab` -> notebooks.  This package holds

* :mod:`rabbit_lab.controllers` -- controllers by name (``io``, ``oracle``, ``rl:POLICY``) as one
  :class:`~rabbit_hzd.walking.ControllerSpec`;
* :mod:`rabbit_lab.demo` -- the main job (``make demo``);
* :mod:`rabbit_lab.sweep` -- robustness sweeps on a process pool or Ray;
* :mod:`rabbit_lab.paper` -- the paper's experiments on the shipped policies (figures 2-4, the
  eigenvalue table);
* :mod:`rabbit_lab.pages` -- results pages as data (JSON) rendered to Markdown;
* :mod:`rabbit_lab.plots` -- eigenvalue plots, phase portraits, heat maps, animations;
* :mod:`rabbit_lab.cli` -- ``python -m rabbit_hzd`` and ``python -m poincare``.

Nothing is imported at import time; import the modules you use.
"""

__all__: list[str] = []
