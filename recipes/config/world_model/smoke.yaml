# A tiny ensemble for smoke tests (seconds).
defaults:
  - default
num_members: 3
num_elites: 2
hidden: 32
layers: 2
max_epochs: 3
