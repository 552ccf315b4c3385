site_name: torchrl_maple
site_description: MAPLE (offline Model-based Adaptable Policy LEarning) as TorchRL modular components
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false  # no web fonts: the site works offline
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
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
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: false
            members_order: source
            filters: public
            heading_level: 2
            show_if_no_docstring: false

# Links to files outside docs/ (recipes, tests, the README) are reported, not fatal: the guide
# pages are also read on GitHub, where those links work. Missing pages and references still fail.
validation:
  omitted_files: info
  absolute_links: info
  unrecognized_links: info
  anchors: info

nav:
  - Home: index.md
  - Guides:
      - Composing a trainer: composing.md
      - Recipes and outputs: recipes.md
      - Datasets: datasets.md
      - Baselines, budgets and the sweep: baselines.md
      - World model: world_model.md
      - MAPLE, trainer and hooks: maple.md
      - Deployment: deploy.md
      - Speed: speed.md
      - Treasure Explorer: treasure.md
      - Deviations from the paper: deviations.md
      - Reliability: reliability.md
      - Minari datasets: minari.md
      - Package layers: layers.md
  - Results:
      - results/index.md
      - cpu budget suite: results/cpu_budget/README.md
      - Table 5, cpu budget: results/table5_cpu/README.md
      - Table 5, MAPLE-200 reduced: results/table5_maple200_reduced/README.md
      - Fig. 11 hidden states: results/fig11/README.md
      - Speed measurements: results/speed/README.md
      - Policy horizon: results/policy_horizon/README.md
      - Budget extension: results/budget_extension/README.md
      - The demo: results/demo/README.md
      - First sweep (Tanh baselines): results/cpu_budget_tanh/README.md
      - Dataset audit: results/dataset_audit/README.md
      - HalfCheetah, oracle dynamics: results/halfcheetah/README.md
      - Claims suite (CPU scale), tasks and pilot: results/claims_cpu/README.md
      - cpu budget sweep history: results/cpu_budget/sweep_history.md
      - World model, speed and accuracy: results/world_model/README.md
      - Baselines beside d3rlpy: results/baselines_vs_d3rlpy/README.md
  - API reference:
      - Data: api/data.md
      - World model: api/world_model.md
      - Environments: api/envs.md
      - Objectives: api/objectives.md
      - Trainers: api/trainers.md
      - Configs: api/configs.md
      - Deployment: api/deploy.md
      - Baselines: api/baselines.md
      - Errors: api/errors.md
