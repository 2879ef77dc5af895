# The docs site: the user guide, results and research pages of docs/, and an API reference built
# from the docstrings (`mkdocs build --strict` in .ci/run: a broken docstring fails CI).
site_name: torchrl_compas
repo_url: https://anonymous.4open.science/r/compas-1E03
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - User guide: guide.md
  - Results: results.md
  - Where we differ from the paper: research.md
  - Performance: performance.md
  - Design: design.md
  - API reference:
      - Models and modules: api/modules.md
      - Losses and baselines: api/objectives.md
      - Configs, keys and saved models: api/config.md
      - Environments and data: api/data.md
      - Metrics and reports: api/metrics.md
      - Planning: api/planning.md
      - Training: api/training.md
validation:
  # pages link to results/ and recipes/ files beside docs/, which the site does not hold
  links:
    not_found: info
    unrecognized_links: info
    absolute_links: info
    anchors: info
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
