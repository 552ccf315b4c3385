# CQL (Kumar et al. 2020) on TorchRL's CQLLoss: recipes/offline.py algo=cql.
# CORL's MuJoCo defaults (configs/offline/cql/*/medium_v2.yaml, algorithms/offline/cql.py).
# Per task: recipes/config/baseline/cql/<task>.yaml.
name: cql
kind: offline
hparams:
  gamma: 0.99
  tau: 0.005                # soft_target_update_rate, every step
  actor_lr: 3.0e-5          # policy_lr
  qvalue_lr: 3.0e-4         # qf_lr
  alpha_lr: 3.0e-5          # the entropy temperature, tuned towards -action_dim
  min_q_weight: 10.0        # cql_min_q_weight (the conservative term's weight)
  num_random: 10            # cql_n_actions
  temperature: 1.0          # cql_temp
  with_lagrange: false      # cql_lagrange
  max_q_backup: false       # cql_max_target_backup
  deterministic_backup: true  # backup_entropy: false
  actor_hidden: [256, 256, 256]
  hidden: [256, 256, 256]   # Q networks
  orthogonal_init: true     # Q networks: orthogonal, gain sqrt(2); last layer gain 1e-2
  normalize_reward: false   # CORL: true on hopper-medium only
  conservative_estimator: cql_h  # the paper's CQL(H) log-sum-exp over 3 x num_random actions a state; torchrl: CQLLoss's own
