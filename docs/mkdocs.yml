# MkDocs configuration of the retro_lmi documentation.
# Build from the repository root:
#   .venv/bin/mkdocs build --strict -f docs/mkdocs.yml -d /tmp/retro_lmi_site
site_name: retro_lmi
site_description: Disconnection-aware attack detection for networked control systems
docs_dir: pages
site_dir: ../build/site
strict: true
use_directory_urls: false

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

# MathJax ships inside the site (hooks/mathjax.py copies it from the installed
# django-static-mathjax package): the pages read offline, with no CDN.
hooks:
  - hooks/mathjax.py

extra_javascript:
  - js/mathjax-config.js
  - js/mathjax/tex-svg.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [../src]
          options:
            extensions:
              - griffe_rst.py:RstToMarkdown
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorial (the paper's example): tutorial.md
  - "How-to: my own pandapower grid": howto-grid.md
  - File formats: formats.md
  - Command line: cli.md
  - Certificates and audit: certificates.md
  - Checking Assumption 1 at scale: scale.md
  - "Example: comparing the designs": compare.md
  - Theory: theory.md
  - Architecture: architecture.md
  - API reference:
      - Overview: api/index.md
      - Model (system, io): api/model.md
      - Assumption 1 (numerics, subsets, kernels, parallel, resilience): api/resilience.md
      - LMI helpers (lmi): api/lmi.md
      - Observers (regions, gains, designs, realize): api/observers.md
      - Verification (verify): api/verify.md
      - Time domain (attacks, simulate, detect, compare, plotting): api/time-domain.md
      - Grids (grids): api/grids.md
      - Other (exceptions, generators, results, report, CLI): api/other.md
