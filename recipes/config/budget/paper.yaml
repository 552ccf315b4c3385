# The papers' budgets: 1M gradient steps (CORL: evaluation every 5,000 steps, 10 episodes);
# MAPLE/MOPO: 1000 epochs x 1000 steps, evaluation every epoch (paper App. B).
name: paper
updates: null
eval_episodes: null
dataset_size: 200000
algos:                  # the model-free baselines (recipes/offline.py; MAPLE/MOPO: budget_algo/<budget>/<algo>.yaml)
  default: {updates: 1000000, eval_every: 5000, eval_episodes: 10}
