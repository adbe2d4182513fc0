# The documentation site: `mkdocs build --strict` (run by .ci/run) or `mkdocs serve`.
# Every page lives in docs/; a page that is not in the nav below still builds (it is
# listed at INFO level, which --strict does not fail on), so new pages can be added to
# the nav at merge time by one line each.
site_name: vlmsearch
site_description: Robot target search with vision-language models under spatial-semantic uncertainty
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
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - mkdocs-click  # docs/cli.md: the CLI reference, generated from the app
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: info
    unrecognized_links: info
nav:
  - Home: index.md
  - Quick start: quickstart.md
  - The command line: commands.md
  - Study folders: outputs.md
  - Concepts: concepts.md
  - The model: model.md
  - Results: results.md
  - Studies:
      - reproduce (all three): studies/reproduce.md
      - Calibration: studies/calibration.md
      - Interface study: studies/interface.md
      - Study engine: studies/engine.md
      - Search study: studies/search.md
      - Sweep: studies/sweep.md
      - Query-policy study: studies/query.md
      - Stop study: studies/stop.md
      - Preset fit: studies/fit_columns.md
  - Guides:
      - The embedded VLM: embedded_vlm.md
      - A real VLM: real_vlm_setup.md
      - Real VLMs at full speed: real_vlm.md
      - Replay: replay.md
      - Environment API: environment.md
      - Extending: extending.md
      - The fit of the paper preset: fit.md
      - Selective querying: querying.md
      - Stopping with a guarantee: stopping.md
      - Unknown candidate count: unknown_count.md
      - Free-form descriptions: descriptions.md
      - Attribute families as data: families.md
      - Size and outline, read from pixels: families/perception.md
      - Baselines from the field: baselines.md
      - Teams of robots: team.md
      - Floor plans: maps.md
      - The 3D world (MiniWorld): world3d.md
      - Reading 3D crops (colour and kind): world3d_perception.md
      - The map study: map_study.md
      - Long horizons (eig-global, branch and bound): long_horizon.md
      - The scale study: scale_study.md
      - Same results on every machine: reproducibility.md
      - Development: development.md
  - CLI reference: cli.md
  - API reference: api.md
