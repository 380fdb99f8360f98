site_name: mwip-cosim
site_description: >-
  FMI 2.0 co-simulation FMUs of a mobile wheeled inverted pendulum balanced by terminal sliding mode
  control with a nonlinear disturbance observer (Ri et al., Math. Probl. Eng. 2014, 284216)
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/literal_indices.py

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The FMUs and their variables: fmus.md
  - Errors and what to do about them: errors.md
  - Using the FMUs in other tools: interoperability.md
  - The FMUs' runtime, platforms and limits: runtime.md
  - The master: master.md
  - Verification: verification.md
  - Studies: studies.md
  - Performance: performance.md
  - Tests and CI: testing.md
  - Architecture: architecture.md
  - Equations: equations.md
  - API:
      - mwip_cosim.master: api/master.md
      - mwip_cosim.scenario: api/scenario.md
      - mwip.core: api/core.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - attr_list
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src, fmu_src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            show_submodules: false
