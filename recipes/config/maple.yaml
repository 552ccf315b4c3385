# MAPLE (or MOPO) on an offline dataset, paper Algorithm 1 / App. B:
#   python recipes/maple.py dataset.path=FILE [algo=maple|mopo|mopo_loose] [task=hopper-medium]
#   python recipes/maple.py +experiment=smoke       (< 1 min on 2 cores)
defaults:
  - dataset: default
  - world_model: default        # trained first unless world_model.path is set
  - algo: maple
  - trainer: default
  - logger: csv
  - task: null                  # null: from the dataset's metadata (env id + quality)
  - budget: none                # none (trainer.*) | smoke | cpu | paper; budget.updates=N works with each
  - optional budget_algo: ${budget}/${algo}  # budget_algo/<budget>/<algo>.yaml: the algo's schedule
  - override hydra/output: recipe
  - override hydra/launcher: joblib   # -m: jobs side by side (hydra/launcher=submitit_slurm|ray)
  - override hydra/help: recipe
  - _self_
env_id: null            # null: the dataset's metadata (env_id), else dataset.env_id, else the task's
allow_env_mismatch: false  # true: use env_id even when the dataset's metadata names another env
seed: 0
device: cpu
precision: auto         # auto (bf16 where the CPU/GPU has it, else fp32) | bf16 | fp32: mixed precision of ensemble training, rollouts, SAC updates
threads: 1              # torch.set_num_threads (1 is fastest on a shared 2-core machine)
progress: true
resume: false           # true: continue from <checkpoint_dir>/checkpoint.pt (reuse hydra.run.dir)
checkpoint_dir: null    # null: <hydra run dir>/checkpoints
hydra:
  sweep:  # -m: <hydra.sweep.dir>/<task>/<algo>/seed_<seed>/; finished jobs skip, killed ones resume
    subdir: ${sweep_subdir:${oc.select:task.name,null},${dataset.path},${algo.name},${seed}}
