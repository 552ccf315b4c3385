# @package _global_
# budget=paper, algo=maple200: 1000 epochs x 1000 steps, evaluation every epoch (paper App. B)
# budget.updates=N replaces the updates; a trainer.* on the command line wins (cli/budgets.py).
budget:
  schedule: {updates: 1000000, eval_every: 1000}   # gradient steps; evaluation every 1000
trainer:
  steps_per_epoch: ${steps_for:${budget.updates},1000}
  epochs: ${epochs_for:${first_set:${budget.updates},${budget.schedule.updates}},${trainer.steps_per_epoch}}
  eval_every: ${every_for:${budget.schedule.eval_every},${trainer.steps_per_epoch},${first_set:${budget.updates},${budget.schedule.updates}}}
  eval_episodes: ${first_set:${budget.eval_episodes},10}
