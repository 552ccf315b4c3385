# @package _global_
# budget=cpu, algo=maple: 40 epochs x 1000 steps = 40,000 updates, evaluated every 5 epochs
# budget.updates=N replaces the updates; a trainer.* on the command line wins (cli/budgets.py).
budget:
  schedule: {updates: 40000, eval_every: 5000}   # gradient steps; evaluation every 5000
trainer:
  steps_per_epoch: ${steps_for:${budget.updates},1000}
  epochs: ${epochs_for:${first_set:${budget.updates},${budget.schedule.updates}},${trainer.steps_per_epoch}}
  eval_every: ${every_for:${budget.schedule.eval_every},${trainer.steps_per_epoch},${first_set:${budget.updates},${budget.schedule.updates}}}
  eval_episodes: ${first_set:${budget.eval_episodes},10}
world_model:
  max_epochs: 75   # m = 20 was still improving at 77 epochs (Walker2d)
