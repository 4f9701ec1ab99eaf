# The documentation site: python3 dev.py docs (mkdocs build --strict into site/).
# Pages are docs/*.md; the home page is README.md (docs/hooks/readme_home.py); the API
# reference is generated from the docstrings by mkdocstrings (docs/api/).
site_name: kspin
site_description: The quantum K-spin Hamiltonian regulariser (H-term) of deep RL, exact and at scale
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  /hooks/
  *.pt
  *.npy
hooks:
  - docs/hooks/readme_home.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: auto
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
nav:
  - Home: index.md
  - Exact theory:
      - kspin.exact: exact.md
      - Bellman fixed points: bellman.md
      - LQ system and variance: lq_and_variance.md
      - Claims audit: claims.md
  - Deep RL:
      - kspin.deep: deep.md
      - Sweeps and statistics: sweeps.md
      - Gait labels: gaits.md
      - SB3 and CleanRL: integrations.md
      - DHN vs DQN: dhn.md
  - Results:
      - Results: results.md
      - Table 2: results/table2.md
      - Table 2 provenance: results/table2/README.md
      - Benchmarks: benchmarks.md
      - Gait labels validated by eye: results/gait_validation/eye_vs_rule.md
      - Fig. 9 summary: figures/fig9_summary.md
      - Fig. 9 summary at 200k steps: results/fig9_200k/fig9_summary.md
  - Experiment records:
      - The Table 2 campaign: records/campaign.md
      - Table 2 in the paper's settings: records/paper_preset.md
      - SAC and SAC+H: records/sac.md
  - API reference:
      - kspin.exact: api/exact.md
      - kspin.deep: api/deep.md
      - Algorithms: api/algos.md
      - Statistics and sweeps: api/sweeps.md
      - kspin.sb3: api/sb3.md
