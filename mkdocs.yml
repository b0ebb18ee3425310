# The documentation site: `mkdocs build --strict` (the `docs` extra), sources in docs/.
site_name: quadsmc_gym
site_description: >-
  The SMC + disturbance-observer quadcopter of Jing et al. (Drones 2023) as MuJoCo and analytic
  plants, Gymnasium environments, gain tuning and the paper's experiments.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _ext/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            docstring_style: google
            # the package documents related parameters together ("lo, hi: the box"), which
            # griffe's Google parser reads as one unknown, untyped name
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            docstring_section_style: list
            members_order: source
            filters: ["!^_"]
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_submodules: false
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            line_length: 88
            show_if_no_docstring: false
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Environments: environments.md
  - How-to:
      - Add a scenario: howto/add-scenario.md
      - Add a trajectory: howto/add-trajectory.md
      - Add a controller: howto/add-controller.md
      - Add an optimiser: howto/add-optimiser.md
  - Results:
      - Paper reports: results.md
      - The paper run (REPORT.md): paper/REPORT.md
      - The three reports compared: paper/README.md
      - Tuning results: tuning/README.md
      - "RL on the motors (PPO)": rl/README.md
      - "The lab world: calibration and validation": lab/README.md
      - "The paper's PID": lab/paper-pid.md
  - API reference:
      - quadsmc_gym: reference/quadsmc_gym.md
      - envs: reference/envs.md
      - plant: reference/plant.md
      - control: reference/control.md
      - world: reference/world.md
      - tune: reference/tune.md
      - jobs: reference/jobs.md
      - paper: reference/paper.md
      - closed_loop: reference/closed_loop.md
      - contracts: reference/contracts.md
      - task: reference/task.md
      - trajectories: reference/trajectories.md
      - metrics: reference/metrics.md
      - flightlog: reference/flightlog.md
