site_name: ipgsim
site_description: Multi-agent navigation interactions generated with Imagined Potential Games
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

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Using ipgsim:
      - CLI: cli.md
      - Scenario format: scenario-format.md
      - Figures and animations: figures.md
      - Data formats: data-formats.md
      - The test bed: test-bed.md
      - Datasets and scale: datasets.md
  - The model and our choices: model.md
  - Reproducing the paper:
      - Table I and the other scenarios: reproducing.md
      - "Report: Table I (20 published cases)": table1/report.md
      - "Report: 200 random cases": random200/report.md
      - Results, run by run: results.md
  - Performance:
      - Benchmarks: benchmarks.md
      - Every measurement: performance.md
  - Glossary: glossary.md
  - Architecture: architecture.md
  - API reference: reference.md

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
