# MAPLE (or MOPO) on an offline dataset, paper Algorithm 1 / App. B:
#   python recipes/maple.py dataset.path=FILE [algo=maple|mopo|mopo_loose] [world_model.path=FILE]
#   python recipes/maple.py preset=smoke            (< 2 min on 2 cores)
defaults:
  - dataset: default
  - world_model: default        # trained first unless world_model.path is set
  - algo: maple
  - trainer: default
  - logger: csv
  - _self_
env_id: null            # null: the dataset's metadata (env_id), else dataset.env_id
preset: null            # smoke: tiny everything on 5,000 generated HalfCheetah-v5 steps
seed: 0
device: cpu
threads: 1              # torch.set_num_threads (1 is fastest on a shared 2-core machine)
progress: true
resume: false           # true: continue from <checkpoint_dir>/checkpoint.pt (reuse hydra.run.dir)
checkpoint_dir: null    # null: <hydra run dir>/checkpoints
presets:                # merged over the config by `preset=NAME`
  smoke:
    dataset: {generate_env: HalfCheetah-v5, generate_size: 5000}
    world_model: {num_members: 3, num_elites: 2, hidden: 32, layers: 2, max_epochs: 3}
    algo: {hidden_size: 32, context_dim: 8, actor_hidden: [64, 64], critic_hidden: [64, 64]}
    trainer: {rollout_batch_size: 200, model_pool_size: 1000, batch_size: 16, steps_per_epoch: 10,
              epochs: 2, eval_episodes: 1, eval_max_steps: 200, checkpoint_every: 1}
hydra:
  run:
    dir: outputs/maple/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
