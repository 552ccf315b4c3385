# @package _global_
# budget=none, algo=maple: the trainer's own schedule (trainer.epochs x trainer.steps_per_epoch)
# unless budget.updates=N (N / steps_per_epoch epochs) or budget.eval_episodes=K is given.
# 1000, 1000 and 10 are trainer/default.yaml's (tests/test_benchmark.py keeps them equal).
trainer:
  steps_per_epoch: ${steps_for:${budget.updates},1000}
  epochs: ${epochs_for:${budget.updates},${trainer.steps_per_epoch},1000}
  eval_episodes: ${first_set:${budget.eval_episodes},10}
