# MOPO-loose (paper App. E.1): MOPO (no context) with MAPLE's models, H, lambda and clip.
name: mopo_loose
context: false
hidden_size: null
context_dim: null
actor_hidden: [256, 256]
critic_hidden: [256, 256]
horizon: 10
penalty_coef: 0.25
penalty_clip: 40.0
penalty_over: all
member_choice: trajectory
termination: null
