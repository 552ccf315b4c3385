# swimmer-medium: Swimmer-v5, medium data made here by the behaviour pipeline (no D4RL counterpart;
# docs/results/claims_cpu/README.md says how the data are made). The paper has no setting for this
# task: every algorithm runs its default H and lambda (MAPLE App. B.3: H = 10, lambda = 0.25;
# MAPLE-200 App. F: H = 20, lambda = 0.25; MOPO: H = 5, lambda = 1.0).
name: swimmer-medium
env_id: Swimmer-v5
quality: medium
maple: {horizon: 10, penalty_coef: 0.25}
maple200: {horizon: 20, penalty_coef: 0.25}
mopo: {horizon: 5, penalty_coef: 1.0}
