# The documentation site: `pip install ".[docs]" && mkdocs build --strict` (docs/install.md).
site_name: swarmfield
site_description: Decentralized control of UAV swarms by artificial potential functions
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default

hooks:
  - tools/mkdocs_hooks.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# result folders the pages link to (their tables and figures), read from the pages that cite them
not_in_nav: |
  /comparison/
  /degradation/

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Install: install.md
  - Scenarios: scenario.md
  - Running:
      - The command line: running.md
      - Output files: output.md
      - Seeing a run: viewing.md
      - In Python: library.md
      - Large swarms: large-swarms.md
  - Studies:
      - Sweeps, maps, tuning, worst cases: studies.md
      - Comparing laws: comparison.md
      - Degradation under imperfect sensing: degradation.md
  - Laws and the safety filter: laws.md
  - Vehicles and the MAVLink bridge: vehicles.md
  - Agents over Zenoh: agents.md
  - Reinforcement learning: envs.md
  - Extending:
      - Extending swarmfield: extending.md
      - Architecture: architecture.md
  - Method:
      - The method as implemented: method.md
      - The reproduction: reproduction.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
  - API reference:
      - swarmfield: api/index.md
      - Scenario schema: api/config.md
      - Scenarios: api/scenario.md
      - Sensing: api/sensing.md
      - Control laws: api/laws.md
      - Safety: api/safety.md
      - Vehicles and dynamics: api/dynamics.md
      - The record: api/record.md
      - Metrics: api/metrics.md
      - Engine: api/engine.md
      - Viewing: api/view.md
      - Studies: api/studies.md
      - Benchmarks: api/benchmarks.md
      - The thesis reproduction: api/reproduction.md
      - RL environments: api/envs.md
      - MAVLink: api/mavlink.md
      - Agents over Zenoh: api/fleet.md
      - Contract checks: api/testing.md
