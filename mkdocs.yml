# The docs site: `make docs` builds it into site/ (git-ignored); the tests build it with --strict
# (tests/docs/test_docs_links.py, test_the_site_builds_strict), which fails on a broken link or
# anchor and on a page not in the nav.
site_name: amsipd
site_description: Real-time configuration-optimizing control of redundant arms by AMSIP
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # the built pages open from the file system too

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

# docs/hooks/repo_tree.py lays the site out as the repository is (docs/..., drivers/...,
# README.md, CHANGELOG.md), so that a relative link means the same on a forge and in the site
hooks:
  - docs/hooks/repo_tree.py
exclude_docs: |
  hooks/

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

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
  - Home: README.md
  - The docs: docs/index.md
  - Using it:
      - Install in a lab: docs/install.md
      - The daemon: docs/daemon.md
      - "Jobs: paths for a running daemon": docs/jobs.md
      - Configuration: docs/configuration.md
      - Robots (DH, planar, URDF): docs/robots.md
      - "The arm in MuJoCo: physics and contacts": docs/mujoco.md
      - The camera: docs/camera.md
      - "Viewing: Foxglove, MCAP, ROS 2": docs/viewing.md
      - Telemetry: docs/telemetry.md
      - "Tuning the GA: amsipd tune": docs/tune.md
  - How it works:
      - Architecture: docs/architecture.md
      - The method: docs/method.md
      - How amsipd reads the paper: docs/spec.md
  - Drivers:
      - Writing a driver: docs/writing-a-driver.md
      - The simulation driver: drivers/pa10_sim/README.md
      - The MuJoCo driver: drivers/mujoco_sim/README.md
      - The PA10 over CAN: drivers/pa10_can/README.md
      - The CAN protocol: drivers/pa10_can/PROTOCOL.md
      - The OpenCV camera: drivers/opencv_camera/README.md
      - A ROS 2 robot (ros2_control): drivers/ros2_control/README.md
      - The Foxglove layout: config/foxglove/README.md
  - Measured:
      - Benchmarks: docs/benchmarks.md
      - Running the benches: bench/README.md
      - Notes: docs/notes.md
      - Changelog: CHANGELOG.md
