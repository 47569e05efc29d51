site_name: fasjax
site_description: >-
  A differentiable, batched JAX simulator of a planar quadrotor under the robust
  fully-actuated-system (FAS) trajectory-tracking controller.
copyright: Copyright &copy; 2026 the fasjax authors (MIT licence)

docs_dir: docs
# scripts and generated data beside the pages are not pages
exclude_docs: |
  *.py
  __pycache__/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: light mode}

# every problem with a link is a warning, and `mkdocs build --strict` fails on warnings
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# the performance tables come from benchmarks/results/*.json at build time;
# the gallery page joins the navigation when it has been generated
hooks:
  - docs/hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRolesAsCode
            docstring_style: google
            filters: public
            members_order: source
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Reproducing the paper: reproduce.md
      - Notes on the paper's mathematics: paper-notes.md
      - The paper audit, measured: paper_audit.md
      - Monte-Carlo sweeps: sweeps.md
      - Devices, workers and hosts: scaling.md
      - Tuning the design: tuning.md
      - Worst-case disturbances: falsify.md
      - Baselines and fasjax compare: baselines.md
  - Design: design.md
  - Performance: performance.md
  - API reference:
      - api/index.md
      - fasjax: api/fasjax.md
      - fasjax.errors: api/errors.md
      - fasjax.families: api/families.md
      - fasjax.controllers: api/controllers.md
      - fasjax.baselines: api/baselines.md
      - fasjax.sweep: api/sweep.md
      - fasjax.compare: api/compare.md
      - fasjax.falsify: api/falsify.md
      - fasjax.reproduce: api/reproduce.md
      - tuning: api/tuning.md
  - Changelog: changelog.md
