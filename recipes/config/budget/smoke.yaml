# Seconds per run, for CI: the baselines' schedule here; MAPLE/MOPO (budget_algo/smoke/) also get toy
# world models and networks.
name: smoke
updates: null           # N: every algorithm runs N gradient steps (MAPLE/MOPO: epochs x steps)
eval_episodes: null     # K: every algorithm's episodes per evaluation
dataset_size: 2000      # transitions per dataset the budget was made for (recipes/collect.py size=)
algos:                  # the model-free baselines (recipes/offline.py; MAPLE/MOPO: budget_algo/<budget>/<algo>.yaml)
  default: {updates: 200, eval_every: 100, eval_episodes: 1, eval_max_steps: 200, batch_size: 64}
