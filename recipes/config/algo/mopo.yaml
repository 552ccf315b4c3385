# @package _global_
# MOPO (Yu et al. 2020): plain SAC (no context), m = 7 (5 elites), per-task H and lambda, no clip.
algo:
  name: mopo
  context: false
  hidden_size: null
  context_dim: null
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  horizon: null           # null: per_task[family][quality] (MOPO's official configs)
  penalty_coef: null
  penalty_clip: null      # no clip
  penalty_over: all
  member_choice: trajectory
  termination: null
  per_task:               # [H, lambda] from github.com/tianheyu927/mopo examples/config/d4rl
    halfcheetah: {random: [5, 0.5], medium: [1, 1.0], medium-replay: [5, 1.0], medium-expert: [5, 5.0]}
    hopper: {random: [5, 1.0], medium: [5, 5.0], medium-replay: [5, 1.0], medium-expert: [5, 1.0]}
    walker2d: {random: [1, 1.0], medium: [5, 5.0], medium-replay: [1, 1.0], medium-expert: [1, 2.0]}
  default_task: [5, 1.0]  # any other dataset
world_model:
  num_members: 7
  num_elites: 5
