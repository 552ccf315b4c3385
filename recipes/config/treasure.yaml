# Treasure Explorer (paper Sec. 5): adaptable (GRU context + MLP) vs conservative (MLP + penalty).
defaults:
  - logger: csv
  - override hydra/output: recipe
  - override hydra/help: recipe
  - _self_
seed: 0
threads: 1                  # torch.set_num_threads (the toy is tiny; more threads only contend)
world_probs: null           # probabilities of (ghost, nothing, treasure); null = uniform (paper)
env:
  ghost_reward: -10.0       # paper: -1 (Sec. 5.1 text) or -10 (its optimal-policy discussion)
  treasure_reward: 10.0
  apple_reward: 1.0
  horizon: 5                # decisions per episode (paper: 5)
ppo:                        # shared by both policies (torchrl_maple.trainers.treasure_ppo.PPOConfig)
  num_envs: 512             # parallel envs = episodes per iteration
  epochs: 4
  minibatches: 2
  lr: 3.0e-3
  clip_epsilon: 0.2
  entropy_coeff: 0.01
  critic_coeff: 0.5
  gamma: 1.0                # undiscounted finite-horizon return
  lmbda: 0.95
  max_grad_norm: 1.0
adaptable:
  iterations: 40
  hidden_size: 64           # GRU units of the context extractor
  context_dim: 16
  num_cells: [64, 64]
conservative:
  iterations: 20
  num_cells: [64, 64]
  unknown_penalty: 100.0    # subtracted from the reward of every "up" during training
eval:
  num_envs: 16              # episodes per world (deterministic policies: all identical)
  every: 2                  # deterministic evaluation every k iterations (learning curve)
