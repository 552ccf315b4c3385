# About a day of 2 CPU cores for the 3-task x 6-algorithm x 3-seed suite (docs/baselines.md,
# Budgets, has the estimate and why no longer run earns its cost here).
# MAPLE/MOPO: 40 epochs x 1000 steps = 40,000 updates at the paper's sizes, evaluated every 5
# epochs. Model-free baselines: 50,000 updates, evaluated every 5,000 (CORL's cadence); CQL, ten
# times costlier per update (10 sampled actions x 3 through two 3 x 256 critics): 20,000,
# evaluated every 2,500. 10 episodes an evaluation. MAPLE-200 (m = 200, H = 20) runs MAPLE's
# schedule. World models train for a number of epochs (the same work on every machine) or stop
# early; each run's summary records its own epochs.
name: cpu
updates: null           # N: every algorithm runs N gradient steps (MAPLE/MOPO: epochs x steps)
eval_episodes: null     # K: every algorithm's episodes per evaluation
dataset_size: 200000    # transitions per dataset the budget was made for (recipes/collect.py size=)
algos:                  # the model-free baselines (recipes/offline.py; MAPLE/MOPO: budget_algo/<budget>/<algo>.yaml)
  default: {updates: 50000, eval_every: 5000, eval_episodes: 10}
  cql: {updates: 20000, eval_every: 2500, eval_episodes: 10}
