# hopper-medium-replay: Hopper-v5, medium-replay data (D4RL: hopper-medium-replay-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: hopper-medium-replay
env_id: Hopper-v5
quality: medium-replay
maple: {horizon: 5, penalty_coef: 1.0}        # H = 5, lambda = 1.0 (App. B.3: Hopper-mixed)
maple200: {horizon: 10, penalty_coef: 0.25}     # H = 10, lambda = 0.25 (App. F: Hopper-mixed)
mopo: {horizon: 5, penalty_coef: 1.0}         # MOPO's examples/config/d4rl/hopper_medium_replay.py
