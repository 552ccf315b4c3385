# halfcheetah-medium-replay: HalfCheetah-v5, medium-replay data (D4RL: halfcheetah-medium-replay-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: halfcheetah-medium-replay
env_id: HalfCheetah-v5
quality: medium-replay
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 0.25}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 5, penalty_coef: 1.0}         # MOPO's examples/config/d4rl/halfcheetah_medium_replay.py
