# @package _global_
# budget=smoke, algo=mopo_loose: 2 epochs x 10 steps, toy world model and networks
# budget.updates=N replaces the updates; a trainer.* on the command line wins (cli/budgets.py).
budget:
  schedule: {updates: 20, eval_every: 10}   # gradient steps; evaluation every 10
trainer:
  steps_per_epoch: ${steps_for:${budget.updates},10}
  epochs: ${epochs_for:${first_set:${budget.updates},${budget.schedule.updates}},${trainer.steps_per_epoch}}
  eval_every: ${every_for:${budget.schedule.eval_every},${trainer.steps_per_epoch},${first_set:${budget.updates},${budget.schedule.updates}}}
  eval_episodes: ${first_set:${budget.eval_episodes},1}
  eval_max_steps: 200
  batch_size: 16
  rollout_batch_size: 100
  model_pool_size: 500
  checkpoint_every: 1
world_model:
  num_members: 3
  num_elites: 2
  hidden: 32
  layers: 2
  max_epochs: 2
algo:
  hidden_size: 32
  context_dim: 8
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
