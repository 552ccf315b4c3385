# walker2d-medium: Walker2d-v5, medium data (D4RL: walker2d-medium-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: walker2d-medium
env_id: Walker2d-v5
quality: medium
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 0.25}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 5, penalty_coef: 5.0}         # MOPO's examples/config/d4rl/walker2d_medium.py
