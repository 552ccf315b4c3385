# MOPO: 7 members, 5 elites.
defaults:
  - default
num_members: 7
num_elites: 5
