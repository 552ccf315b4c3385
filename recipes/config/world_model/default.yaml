# MAPLE's dynamics ensemble (paper App. B.2.1): m = 20 members, 14 elites, 4 x 200 SiLU.
num_members: 20
num_elites: null        # null: int(m / 7 * 5)
hidden: 200
layers: 4
holdout_size: null      # null: min(0.2 N, 1000)
patience: 5             # epochs without any member improving before stopping
max_epochs: null        # null: until early stopping
max_seconds: null       # wall-clock cap of training (null: none); a resumed run counts the seconds before
checkpoint_seconds: 300 # write <run dir>/checkpoints/world_model_training.pt this often (0: every epoch; null: never)
batch_size: 256         # transitions per member per step
lr: 1.0e-3
precision: ${oc.select:precision,auto}   # the run's precision (auto | bf16 | fp32)
path: null              # a saved world model to load instead of training (null: train)
