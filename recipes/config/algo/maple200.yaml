# @package _global_
# MAPLE-200 (paper Sec. 6.3.2, App. E.2): m = 200 members (142 elites, int(m / 7 * 5)), H = 20,
# lambda 0.25 (Hopper 1.0; HalfCheetah-expert keeps MAPLE-20's H = 10, lambda 5.0); the rest as MAPLE.
algo:
  name: maple200
  context: true
  hidden_size: 128
  context_dim: 16
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  horizon: null             # null: per_task[family][quality], else default_task
  penalty_coef: null
  penalty_clip: 40.0
  penalty_over: all
  member_choice: trajectory
  termination: null
  per_task:                 # [H, lambda] (paper App. E.2)
    halfcheetah: {random: [20, 0.25], medium: [20, 0.25], medium-replay: [20, 0.25],
                  medium-expert: [20, 0.25], expert: [10, 5.0]}
    hopper: {random: [20, 1.0], medium: [20, 1.0], medium-replay: [10, 0.25],
             medium-expert: [20, 1.0], expert: [20, 1.0]}
    walker2d: {random: [20, 0.25], medium: [20, 0.25], medium-replay: [20, 0.25],
               medium-expert: [20, 0.25], expert: [20, 0.25]}
  default_task: [20, 0.25]  # any other dataset
world_model:
  num_members: 200
  num_elites: null          # null: int(m / 7 * 5) = 142
