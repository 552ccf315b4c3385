# Train MAPLE's dynamics ensemble: python recipes/train_world_model.py dataset.path=FILE
defaults:
  - dataset: default
  - world_model: default
  - _self_
preset: null            # smoke: a tiny ensemble on 5,000 generated HalfCheetah-v5 steps (< 2 min)
seed: 0
device: cpu
threads: 1              # torch.set_num_threads (1 is fastest on a shared 2-core machine)
logger: csv             # a torchrl.record.loggers.get_logger type
progress: true
presets:                # merged over the config by `preset=NAME`
  smoke:
    dataset: {generate_env: HalfCheetah-v5, generate_size: 5000}
    world_model: {num_members: 3, num_elites: 2, hidden: 32, layers: 2, max_epochs: 3}
hydra:
  run:
    dir: outputs/train_world_model/${now:%Y-%m-%d_%H-%M-%S}
