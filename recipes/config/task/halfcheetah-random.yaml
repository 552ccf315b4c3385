# halfcheetah-random: HalfCheetah-v5, random data (D4RL: halfcheetah-random-v2)
# Per-task rollout length H and penalty coefficient lambda of each algorithm; the algo configs
# read them as ${oc.select:task.<algo>.horizon,<default>}.
name: halfcheetah-random
env_id: HalfCheetah-v5
quality: random
maple: {horizon: 10, penalty_coef: 0.25}        # H = 10, lambda = 0.25 (App. B.3: every task but two)
maple200: {horizon: 20, penalty_coef: 0.25}     # H = 20, lambda 1.0 on Hopper, 0.25 else (App. F)
mopo: {horizon: 5, penalty_coef: 0.5}         # MOPO's examples/config/d4rl/halfcheetah_random.py
