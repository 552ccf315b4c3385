# halfcheetah-medium-expert: HalfCheetah-v5, medium-expert data (D4RL: halfcheetah-medium-expert-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: halfcheetah-medium-expert
env_id: HalfCheetah-v5
quality: medium-expert
maple: {horizon: 10, penalty_coef: 5.0}        # lambda = 5.0 (App. B.3: HalfCheetah-med-expert)
maple200: {horizon: 10, penalty_coef: 5.0}     # H = 10, lambda = 5.0 (App. F: as MAPLE)
mopo: {horizon: 5, penalty_coef: 5.0}         # MOPO's examples/config/d4rl/halfcheetah_medium_expert.py
