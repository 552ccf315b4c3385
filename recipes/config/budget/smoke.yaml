# Seconds per run, for CI: tiny networks are not set here, only the schedule.
name: smoke
updates: null           # N: every algorithm runs N gradient steps (MAPLE/MOPO: epochs x steps)
eval_episodes: null     # K: every algorithm's episodes per evaluation
dataset_size: 2000      # transitions per dataset the budget was made for (recipes/collect.py size=)
algos:
  default: {updates: 200, eval_every: 100, eval_episodes: 1, eval_max_steps: 200, batch_size: 64}
  maple: &model_based
    updates: 20
    steps_per_epoch: 10
    eval_every: 10
    eval_episodes: 1
    eval_max_steps: 200
    batch_size: 16
    trainer: {rollout_batch_size: 100, model_pool_size: 500, checkpoint_every: 1}
    world_model: {num_members: 3, num_elites: 2, hidden: 32, layers: 2, max_epochs: 2}
    algo: {hidden_size: 32, context_dim: 8, actor_hidden: [64, 64], critic_hidden: [64, 64]}
  mopo: *model_based
