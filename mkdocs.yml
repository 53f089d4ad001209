site_name: tiltrack
site_description: Image-based visual tracking control of a mobile robot with a tilt camera (Tsai & Song)
repo_url: https://github.com/tiltrack/tiltrack
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.arithmatex
hooks:
  - docs/hooks/scenario_keys.py
  - docs/hooks/mode_table.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
nav:
  - Home: index.md
  - User guide:
      - Getting started: getting-started.md
      - The model and the experiment: model.md
      - Writing a scenario: scenarios.md
      - "A real robot: robustness": robustness.md
      - Physics world: physics.md
      - Vision in the loop: vision.md
      - ROS 2: ros.md
      - Recordings: recordings.md
      - The remote console: console.md
      - Your robot: your-robot.md
      - Studies: studies.md
      - Learning (Gymnasium): learning.md
      - Reliability: reliability.md
      - Performance: performance.md
  - Design: design.md
  - Python API:
      - Overview: api.md
      - The model: reference/model.md
      - Control and estimation: reference/control.md
      - Scenarios and simulation: reference/simulation.md
      - Experiments: reference/experiments.md
      - Vision: reference/vision.md
      - Physics world: reference/physics.md
      - ROS 2: reference/ros.md
      - The remote console: reference/console.md
      - Recordings: reference/recording.md
      - Gymnasium environment: reference/gym.md
      - Outputs and tools: reference/io.md
