# No budget (recipes/maple.py's default): the trainer's own schedule, trainer.epochs x
# trainer.steps_per_epoch, and every trainer.* override as given. Two keys still apply:
#   budget.updates=N        N gradient steps: N / trainer.steps_per_epoch epochs (MAPLE/MOPO);
#                           recipes/offline.py budget=none needs it (every algorithm's steps)
#   budget.eval_episodes=K  K episodes per evaluation
name: null
updates: null
eval_episodes: null
algos: {}               # (MAPLE/MOPO: budget_algo/none/<algo>.yaml reads updates and eval_episodes)
