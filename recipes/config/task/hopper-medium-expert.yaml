# hopper-medium-expert: Hopper-v5, medium-expert data (D4RL: hopper-medium-expert-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: hopper-medium-expert
env_id: Hopper-v5
quality: medium-expert
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 1.0}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 5, penalty_coef: 1.0}         # MOPO's examples/config/d4rl/hopper_medium_expert.py
