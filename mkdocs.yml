# The documentation site: `make docs` builds it into site/ (tests/test_docs.py builds it with
# --strict, so a broken link, a missing anchor or a page left out of the nav fails the tests).
site_name: reliefgraph
site_description: Bas-reliefs from normal images, 3D models, depth maps and photographs, as YAML node graphs
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

# docs/ also holds the scripts that make its pictures and this site's hook
exclude_docs: |
  *.py

# the node reference, the writers and presets tables and recipe charts are made from the code
hooks:
  - docs/build_hooks.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

nav:
  - Home: index.md
  - Using it:
      - Recipes: recipes.md
      - Command line: cli.md
      - Tuning and making: tuning.md
      - Carving: carving.md
      - Studio: studio.md
      - Sweeps and batches: sweeps.md
      - Python API: api.md
      - Classic methods: classic.md
      - Blender: blender.md
  - Reference:
      - Conventions: conventions.md
      - Nodes: nodes.md
      - Run report: report.md
      - Caching and files: caching.md
      - Choices: choices.md
  - Inside:
      - Architecture: architecture.md
      - Benchmarks: benchmarks.md
      - Benchmark results: bench/RESULTS.md
      - Contributing: contributing.md
