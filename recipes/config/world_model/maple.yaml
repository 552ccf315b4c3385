# MAPLE-20 (paper): 20 members, 14 elites.
defaults:
  - default
num_members: 20
