# @package _global_
# recipes/maple.py +experiment=smoke: every part at toy sizes on 5,000 generated HalfCheetah-v5
# steps (~15 s on 2 cores). `--cfg job` shows exactly these values; the command line still wins
# (+experiment=smoke trainer.epochs=1).
defaults:
  - override /dataset: smoke
world_model:             # values, not `override /world_model: smoke`: algo=mopo sets 7 members
  num_members: 3
  num_elites: 2
  hidden: 32
  layers: 2
  max_epochs: 3
algo:
  hidden_size: 32
  context_dim: 8
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
trainer:
  rollout_batch_size: 200
  model_pool_size: 1000
  batch_size: 16
  steps_per_epoch: ${steps_for:${budget.updates},10}   # 10; budget.updates=N: N / 10 epochs
  epochs: ${epochs_for:${budget.updates},${trainer.steps_per_epoch},2}
  eval_episodes: ${first_set:${budget.eval_episodes},1}
  eval_max_steps: 200
  checkpoint_every: 1
