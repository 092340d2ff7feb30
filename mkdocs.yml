site_name: jaxhybrid
site_description: Hybrid probabilistic trajectory optimisation with null-space exploration, in JAX
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.suggest

exclude_docs: |
  _ext/
  results/**/*.md

validation:
  nav:
    omitted_files: info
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
  - pymdownx.details
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - _js/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

hooks:
  - docs/_ext/api_pages.py

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_section_style: list
            docstring_options:
              ignore_init_summary: true
              warn_missing_types: false
              warn_unknown_params: false
            extensions:
              - docs/_ext/rest_roles.py:RestRoles
            filters: ["!^_"]
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: true
            show_source: false
            show_signature_annotations: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            signature_crossrefs: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your robot: tutorials/your-robot.md
      - Leave-one-out evaluation: tutorials/leave-one-out.md
      - Sweeps on a cluster: sweeps.md
  - Guides:
      - Running the command line: runtime.md
      - Full-pose tasks: orientation.md
      - Rendering: rendering.md
  - The paper reproduction: paper.md
  - The method: method.md
  - Fusion of both models: fusion.md
  - GMM states and joint limits: model-selection.md
  - Results: results.md
  - Benchmarks:
      - benchmarks.md
      - Compile time: compile.md
      - GPU: gpu.md
  - Reliability: reliability.md
  - API reference:
      - api/index.md
      - Primitives: api/primitives.md
      - Kinematics: api/kinematics.md
      - Demonstrations: api/demos.md
      - Methods: api/methods.md
      - Application: api/app.md
      - The paper's application: api/paper.md
