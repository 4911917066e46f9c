site_name: jaxdrum
site_description: Differentiable JAX model of the free surface of granular beds in rotating drums, with inverse fitting
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - The method: method.md
  - Surface models: models.md
  - Commands:
      - Overview: commands.md
      - Scenes and jaxdrum run: scenes.md
      - Sensitivity analysis: sensitivity.md
      - "Calibration: jaxdrum fit": calibration.md
      - "DEM drums: jaxdrum dem": dem.md
      - "Particle data: jaxdrum surface": surface.md
      - Running on a cluster: cluster.md
  - Speed and benchmarks: speed.md
  - Python API:
      - Overview: api/index.md
      - jaxdrum: api/jaxdrum.md
      - fitting: api/fitting.md
  - Notebooks:
      - Reproduction of the paper: notebooks/reproduction.ipynb
      - Sweeps and regime maps: notebooks/sweeps.ipynb
      - Sensitivity: notebooks/sensitivity.ipynb
      - Calibration: notebooks/calibration.ipynb
      - DEM validation: notebooks/dem_validation.ipynb
      - Surface models compared: notebooks/models.ipynb
      - The flowing layer against cascading DEM: notebooks/flowing_layer.ipynb
      - Long DEM drums, Eq. [2] and the closure: notebooks/axial_validation.ipynb
  - Design: design.md
  - Tests: tests.md
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true
hooks:
  - docs/_hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["notebooks/*.ipynb"]
      include_source: false
      cache: false
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              returns_multiple_items: false
              returns_named_value: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            extensions:
              - docs/_hooks.py:LazyExports
exclude_docs: |
  _*.py
