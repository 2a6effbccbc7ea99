# The docs site: `make docs` serves it, `make docs-build` builds it into site/ with every warning
# an error (.ci/run). The pages are docs/*.md; the API reference (docs/api.md) is rendered from
# the docstrings by mkdocstrings. The page list is here, in one place.
site_name: flowtrack
site_description: A testbed for real-time UAV path planning (EKF, 3-D LGVF, IFDS, receding-horizon optimisation)
docs_dir: docs
exclude_docs: griffe_params.py
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Using flowtrack: usage.md
  - Scenario files: scenario-format.md
  - Method: method.md
  - Planners: planners.md
  - Aircraft and autopilot: aircraft.md
  - Recordings: recording.md
  - Batch runs and reports: batch.md
  - Finding failures: search.md
  - Gymnasium environment: gym.md
  - Results: results.md
  - Engineering notes: engineering.md
  - Python API: api.md

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          # pyproject.toml maps the package flowtrack to the repository root, which griffe's
          # static finder cannot follow: `make docs` / `make docs-build` link its packages
          # into build/griffe/flowtrack/ (see the Makefile).
          paths: [build/griffe]
          options:
            docstring_style: numpy
            # `name : what it is` items without types (docs/griffe_params.py)
            extensions: [docs/griffe_params.py:PlainParameters]
            show_source: false
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            show_root_heading: true
            heading_level: 2
            members_order: source

# A link to a missing page or heading is a warning, so the strict build fails on it.
validation:
  links:
    anchors: warn
