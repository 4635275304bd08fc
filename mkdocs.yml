site_name: echovox
site_description: Rust-accelerated point-cloud and volume engine for tracked ultrasound
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
  navigation_depth: 3
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Freehand reconstruction: guides/reconstruction.md
      - A-mode bone tracking: guides/amode.md
      - Optical tracking: guides/tracking.md
      - Calibration: guides/calibration.md
      - Evaluation: guides/evaluation.md
      - Streaming: guides/streaming.md
      - Batch: guides/batch.md
      - Looking at results: guides/viewing.md
      - The reference data: guides/data.md
  - Command line: command-line.md
  - API reference: api.md
  - Conventions: conventions.md
  - Benchmarks: benchmarks.md
  - Development: development.md
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: null
            show_source: false
            members_order: source
            show_root_heading: false
            heading_level: 3
