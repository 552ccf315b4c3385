# 5,000 uniform-random HalfCheetah-v5 steps, collected into the run directory (smoke tests).
defaults:
  - default
generate_env: HalfCheetah-v5
generate_size: 5000
