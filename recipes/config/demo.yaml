# make demo: MAPLE and MOPO on one Hopper-v5 medium dataset at reduced scale (recipes/demo.py):
#   python recipes/demo.py                                 (~7 min on 2 cores)
#   python recipes/demo.py epochs=4 steps=50 size=10000    (a quicker look)
#   python recipes/demo.py env=HalfCheetah-v5              (another medium task)
# Each algorithm runs with recipes/config/maple.yaml composed at the sizes below.
defaults:
  - override hydra/output: recipe
  - override hydra/help: recipe
  - _self_
out: outputs/demo       # the dataset, world model, runs, summary.json and learning_curves.png
env: Hopper-v5          # a gymnasium id with a shipped medium snapshot
precision: auto         # auto | bf16 | fp32
algos: [maple, mopo]
batch_size: 32          # MAPLE segments per update (MOPO: 256 transitions)
size: 20000             # transitions in the dataset
members: 7              # ensemble members (paper: 20)
epochs: 24              # policy epochs (paper: 1000)
steps: 500              # SAC steps per epoch (paper: 1000)
wm_epochs: 60           # world model epochs (a fixed count: reproducible)
wm_seconds: 900         # world model time cap (a safety)
eval_episodes: 3
eval_every: 2
seed: 0
parallel: null          # true: MOPO in a second process beside MAPLE; null: when 2+ cores
threads: 1              # torch threads (1 is fastest on a shared 2-core machine)
