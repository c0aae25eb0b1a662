site_name: rabbit-hzd
site_description: Model-based and learning-enhanced control of the five-link planar biped RABBIT
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - scripts/mkdocs_hooks.py
exclude_docs: |
  rl_runs/
  behaviour/
  bench_rl_learners/
  *.json
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            show_signature_annotations: true
            filters: ["!^_"]
nav:
  - Home: index.md
  - Guides:
      - Bring your own controller: guide/own_controller.md
      - Does it transfer?: guide/transfer.md
  - Results:
      - The paper, reproduced: rl_results.md
      - Baseline controllers: results.md
      - Controllers side by side: controllers.md
      - Robustness maps: robustness.md
      - Plant families: plant_families.md
      - The family policy: family_quality.md
      - The RL environment: rl_env.md
      - DDPG: ddpg.md
      - Gaits: gaits.md
      - "A gait for the uncertain robot": family_gait.md
      - "The family policy on the robust gait": family_robust.md
      - "MuJoCo: the contact": mujoco_contact.md
      - "MuJoCo: sim to sim": sim_to_sim.md
      - "The CLF-QP across plants": qp_range.md
      - Benchmarks: benchmarks.md
      - Bad inputs and faults: bad_inputs.md
  - API reference:
      - rabbit_hzd: api/rabbit_hzd.md
      - bezier_gaits: api/bezier_gaits.md
      - poincare: api/poincare.md
      - rl: api/rl.md
      - rabbit_lab: api/rabbit_lab.md
