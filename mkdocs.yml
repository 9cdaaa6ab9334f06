# The documentation site: `pip install -e '.[docs]'`, then `mkdocs serve` (or `mkdocs build --strict`,
# which the test suite runs: a broken link, anchor or API reference fails the build). Builds offline:
# no web fonts, no social cards, nothing fetched.
site_name: urdfcal
site_description: Kinematic calibration of serial robot arms from pivot touches, URDF in, corrected URDF out
docs_dir: docs
site_dir: site
use_directory_urls: false  # the built site opens from file:// as well as from a server

theme:
  name: material
  font: false  # Google Fonts would be fetched by the reader's browser; use the system fonts
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md  # generated from README.md by docs/hooks.py
  - Method: method.md
  - Commands: commands.md
  - Data formats: data-formats.md
  - Robots and ROS files: robots.md
  - Recording live: record.md
  - Recording from ROS: recording.md
  - Viewer: viewer.md
  - Results: results.md
  - Reliability: reliability.md
  - API:
      - Public API: api.md
      - Layers: layers.md

# helpers' notes (docs/notes/<branch>.md) wait there to be folded into the pages; the hook is code
exclude_docs: |
  /notes/
  /hooks.py

extra_css:
  - stylesheets/extra.css  # wider pages: the benchmark tables are printed 100-170 columns wide

hooks:
  - docs/hooks.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 3
            merge_init_into_class: true
            docstring_options:
              warn_missing_types: false  # the docstrings give units and shapes; types are in the signatures
