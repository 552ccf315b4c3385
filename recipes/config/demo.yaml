# make demo: MAPLE and MOPO on one Pendulum-v1 medium dataset at reduced scale (recipes/demo.py),
# then each policy deployed in the original and two changed worlds (mass x 1.5 / x 0.5):
#   python recipes/demo.py                                 (~5-10 min on 2 cores)
#   python recipes/demo.py epochs=4 steps=50 size=10000    (a quicker look)
#   python recipes/demo.py env=Hopper-v5 epochs=24 eval_every=2 wm_epochs=60   (a MuJoCo task)
# Each algorithm runs with recipes/config/maple.yaml composed at the sizes below.
defaults:
  - override hydra/output: recipe
  - override hydra/help: recipe
  - _self_
out: outputs/demo       # the dataset, world model, runs, summary.json and learning_curves.png
env: Pendulum-v1        # a gymnasium id with a shipped medium snapshot (MAPLE converges here)
precision: auto         # auto | bf16 | fp32
algos: [maple, mopo]
batch_size: 32          # MAPLE segments per update (MOPO: 256 transitions)
size: 20000             # transitions in the dataset
members: 7              # ensemble members (paper: 20)
epochs: 10              # policy epochs (paper: 1000)
steps: 500              # SAC steps per epoch (paper: 1000)
wm_epochs: 20           # world model epochs (a fixed count: reproducible)
wm_seconds: 900         # world model time cap (a safety)
eval_episodes: 5
eval_every: 1
adapt_episodes: 10      # deployed episodes in the original and each changed world (0: skip)
seed: 0
parallel: null          # true: MOPO in a second process beside MAPLE; null: when 2+ cores
threads: 1              # torch threads (1 is fastest on a shared 2-core machine)
