site_name: bayesmotion
site_description: 3-D human motion from a single camera's 2-D view, by Bayesian inference with a motion prior learned from motion capture.
repo_url: https://github.com/bayesmotion/bayesmotion
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - User guide: user-guide.md
  - Files: file-formats.md
  - Writing plugins: plugins.md
  - Architecture: architecture.md
  - The math: math.md
  - API: api.md
  - Development: development.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            docstring_style: google
            members_order: source
            show_root_heading: true
            heading_level: 2
validation:
  links:
    not_found: warn
    anchors: warn
