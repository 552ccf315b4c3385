# hopper-expert: Hopper-v5, expert data (D4RL: hopper-expert-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: hopper-expert
env_id: Hopper-v5
quality: expert
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 1.0}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 5, penalty_coef: 1.0}         # MOPO has no expert config: its default
