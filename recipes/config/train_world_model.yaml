# Train MAPLE's dynamics ensemble:
#   python recipes/train_world_model.py dataset.path=FILE [world_model=maple|mopo|maple200]
#   python recipes/train_world_model.py dataset=smoke world_model=smoke    (< 1 min)
defaults:
  - dataset: default
  - world_model: default
  - logger: csv
  - override hydra/output: recipe
  - override hydra/help: recipe
  - _self_
seed: 0
device: cpu
precision: auto         # auto (bf16 where the hardware has it) | bf16 | fp32: the ensemble's products in bfloat16 (weights, Adam fp32)
threads: 1              # torch.set_num_threads (1 is fastest on a shared 2-core machine)
progress: true
resume: false           # true: continue from <hydra.run.dir>/checkpoints/world_model_training.pt (the killed run's dir)
