# A day of 2 CPU cores for the 3-task x 6-algorithm x 3-seed suite (docs/baselines.md has the
# estimate): MAPLE/MOPO 40 epochs x 1000 steps = 40,000 updates at the paper's sizes (twice the
# 20,000 updates at which both stand still on HalfCheetah-medium; measured since: 40,000 do not
# leave it there, and neither did 100,000 for MOPO, so no longer run earns its cost here;
# docs/baselines.md, Budgets), evaluated every 5 epochs;
# the model-free baselines 50,000 updates, evaluated every 5,000 (CORL's cadence), except CQL,
# ten times costlier per update (10 sampled actions x 3 through two 3 x 256 critics): 20,000,
# evaluated every 2,500; 10 episodes. MAPLE-200 (m = 200, H = 20) runs MAPLE's schedule; its
# 200-member ensemble costs ~10x a 20-member one per epoch (~320 s here).
# World models: a number of epochs (work, the same on every machine), or early stopping first.
# Until the twelfth session these were wall-clock caps (1,800 s for m = 20, 7,200 s for m = 200,
# 900 s for m = 7), so a run's epochs depended on the machine and its load: the two Walker2d
# MAPLE seeds got 77 and 31 epochs on the same machine. The epochs are what those caps gave with
# two cores to themselves (m = 20 in bf16: 69 on Hopper, 77 on Walker2d; m = 7: 39-42; m = 200:
# the ~22 estimated); the ledger's summaries record each run's own epochs.
name: cpu
updates: null           # N: every algorithm runs N gradient steps (MAPLE/MOPO: epochs x steps)
eval_episodes: null     # K: every algorithm's episodes per evaluation
dataset_size: 200000    # transitions per dataset recipes/benchmark.py collects
algos:
  default: {updates: 50000, eval_every: 5000, eval_episodes: 10}
  cql: {updates: 20000, eval_every: 2500, eval_episodes: 10}
  maple:
    updates: 40000
    steps_per_epoch: 1000
    eval_every: 5000
    eval_episodes: 10
    world_model: {max_epochs: 75}   # m = 20 was still improving at 77 epochs (Walker2d)
  maple200:
    updates: 40000
    steps_per_epoch: 1000
    eval_every: 5000
    eval_episodes: 10
    world_model: {max_epochs: 22}
  mopo:
    updates: 40000
    steps_per_epoch: 1000
    eval_every: 5000
    eval_episodes: 10
    world_model: {max_epochs: 40}
