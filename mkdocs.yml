site_name: ThermoPilot
site_description: BMS trend logs -> physics-informed zone model -> an HVAC controller an operator can deploy
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
extra_css:
  - stylesheets/extra.css
hooks:
  - docs/hooks/reference.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
exclude_docs: |
  benchmarks/
  hooks/
  screenshots/*.py
  screenshots/*.sh
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Bring your own building: own-building.md
  - Operator's guide: operators.md
  - Run it on your building (BACnet): serve.md
  - The drift story:
      - A regime change, found and retrained: drift-story.md
      - No change, no retrain: drift-story-no-change.md
  - Reference:
      - Site file: site-file-reference.md
      - Site files explained: site-files.md
      - Command line: cli.md
      - What happens to raw data: raw-data.md
      - Where outputs land: outputs.md
  - Model and consistency: model.md
  - Control and evaluation: control.md
  - Fleet and scale-out: fleet.md
  - Benchmarks: benchmarks.md
  - Studies:
      - The real office: study_link_office/study.md
      - A year of the virtual site: study_virtual_year/study.md
  - Screenshots: screenshots.md
