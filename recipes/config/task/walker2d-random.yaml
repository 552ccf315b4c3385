# walker2d-random: Walker2d-v5, random data (D4RL: walker2d-random-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: walker2d-random
env_id: Walker2d-v5
quality: random
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 0.25}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 1, penalty_coef: 1.0}         # MOPO's examples/config/d4rl/walker2d_random.py
