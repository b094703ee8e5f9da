# The documentation site: `make docs` builds it from docs/ into build/site/ with warnings as errors
# (tests/test_docs.py builds it too and checks every internal link). The API reference is read
# from the docstrings by mkdocstrings (griffe, statically: nothing is imported); the command-line
# reference is generated from the parser by docs/hooks/cli_reference.py.
site_name: caterpillar
site_description: >-
  Decentralized gait control of a soft caterpillar robot on ROS 2 (Umedachi et al. 2016), version 0.1.0
docs_dir: docs
site_dir: build/site
strict: true
use_directory_urls: false  # pages are .html files: the site also reads from the file system
exclude_docs: |
  hooks/

theme:
  name: material
  font: false  # no web fonts fetched: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

hooks:
  - docs/hooks/cli_reference.py

extra_css:
  - stylesheets/docstrings.css

validation:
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
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [!relative $config_dir]  # plant_sim/PROTOCOL.md, from any working folder
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [segment_controller, plant_sim, caterpillar_bringup]
          options:
            allow_inspection: false  # griffe reads the source; rclpy and numba are never imported
            docstring_style: null  # plain prose docstrings: rendered as Markdown, no sections parsed
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_bases: true

nav:
  - Home: index.md
  - Guides:
      - Set-up and environment: guides/setup.md
      - Launching and the Python API: guides/launching.md
      - The caterpillar tool and parameters: guides/tool.md
      - The node graph: guides/node-graph.md
      - Several hosts: guides/hosts.md
      - Secure runs: guides/secure.md
      - Recording, inspecting, replaying: guides/recording.md
      - The demo and animations: guides/demo.md
      - Viewing live in Foxglove: guides/foxglove.md
      - The robot: guides/robot.md
      - Reproducing the paper: guides/reproduction.md
      - Studies on Dask: guides/studies.md
      - Learning a feedback law: guides/learning.md
      - A body with weight (MuJoCo): guides/mujoco.md
      - Performance: guides/performance.md
      - Fuzzing: guides/fuzzing.md
      - Tests: guides/tests.md
      - Design: guides/design.md
  - Reference:
      - Python API: reference/api.md
      - The model and its analysis: reference/science.md
      - Nodes, messages and backends: reference/nodes.md
      - Recordings: reference/recordings.md
      - The robot's wire protocol: reference/protocol.md
      - Command line: reference/cli.md
