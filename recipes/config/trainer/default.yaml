# The trainer (paper App. B, reference-notes section 4). Batches count segments (MOPO: transitions).
rollout_batch_size: 50000   # start states per rollout round (one round per epoch)
model_pool_size: 250000     # FIFO pool of imagined segments (5 rounds)
batch_size: 256
real_ratio: 0.05            # share of offline segments in each batch
lr: 3.0e-4                  # actor, critics and alpha
gamma: 0.99
tau: 5.0e-3
alpha_init: 1.0
target_entropy: null        # null: -action_dim
steps_per_epoch: 1000
epochs: 1000
refresh_every: 4            # epochs between re-inferring the offline hidden states
eval_every: 1
eval_episodes: 10
eval_max_steps: null        # null: the env's time limit
checkpoint_every: 1         # epochs between checkpoints (~7 MB each): a killed run loses one epoch at most
