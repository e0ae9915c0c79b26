site_name: granbreak
site_description: Energy-landscape breakage of crushable grains in 2D DEM
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - The method: method.md
  - Architecture: architecture.md
  - DEM runs: dem.md
  - Comminution (the long run): comminution.md
  - ParaView and movies: outputs.md
  - Sweeps on Dask: sweeps.md
  - Single particle: single_particle.md
  - DEM integration (your own loop): integration.md
  - Custom loop example: custom_loop.md
  - Performance: performance.md
  - API reference:
      - api/index.md
      - Public API: api/granbreak.md
      - Core: api/core.md
      - Single particle: api/disc.md
      - DEM: api/dem.md
      - DEM engine: api/engine.md
      - Outputs and sweeps: api/outputs.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
validation:
  omitted_files: warn          # every page is in the nav
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
