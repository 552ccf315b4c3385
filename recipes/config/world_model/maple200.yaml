# MAPLE-200 (paper): 200 members, 142 elites.
defaults:
  - default
num_members: 200
