site_name: ipmj
site_description: A MuJoCo-physics cart-pole testbed that reproduces "Hybrid Fuzzy Control of Nonlinear Inverted Pendulum System"
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The physics: physics.md
  - Controllers and the loop: controllers.md
  - Reproducing the paper: reproduction.md
  - The physical limit: physical-limit.md
  - Your rig: your-rig.md
  - Your own controller: own-controller.md
  - Learning environments: learning.md
  - Sweeps and Ray clusters: sweeps.md
  - Logs, Foxglove and video: logs.md
  - Reliability: reliability.md
  - Performance:
      - performance.md
      - Closed loop: benchmarks/bench_closed_loop.md
      - Batched runs: benchmarks/bench_batch.md
      - Fuzzy evaluator: benchmarks/bench_fuzzy.md
      - Reproduction: benchmarks/bench_reproduce.md
      - Sweeps: benchmarks/bench_sweep.md
      - Logging: benchmarks/bench_logging.md
      - Environments: benchmarks/bench_envs.md
      - Time-optimal bounds: benchmarks/bench_bound.md
      - Identification: benchmarks/bench_identify.md
      - Figures once in docstrings: figures-from-docstrings.md
  - Design: design.md
  - API reference: api.md
