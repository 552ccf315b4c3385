# Train a SAC behaviour policy online (D4RL-style snapshots): python recipes/behavior.py env=Hopper-v5
defaults:
  - logger: csv
  - override hydra/output: recipe
  - override hydra/help: recipe
  - _self_
env: HalfCheetah-v5          # a gymnasium id with a Box action space
seed: 0
sac:
  total_steps: 300000        # env steps of the whole run (a resumed run counts its earlier steps)
  init_random_steps: 5000    # uniform random actions before learning starts
  batch_size: 256
  utd: 1                     # gradient updates per env step
  hidden: [256, 256]
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  buffer_size: 1000000
  eval_every: 10000          # each evaluation saves a snapshot
  eval_episodes: 5           # stochastic-action episodes per evaluation
  checkpoint_every: 10000
medium_target: null          # null: D4RL's medium return (Hopper 1420, HalfCheetah 4770, Walker2d 3200)
steps_after_target: null     # stop this many steps after first reaching the medium target (null: never)
run_dir: null                # checkpoints + snapshots; null: hydra's run dir. Reuse it to resume.
resume: true
train: true                  # false: only summarise (and publish) the evaluations already in run_dir
publish: false               # copy the chosen snapshots into publish_root and update its manifest
publish_root: null           # null: the package's torchrl_maple/behavior/snapshots/
n_replay: 4                  # snapshots before medium kept for medium-replay
threads: 1                   # torch.set_num_threads
