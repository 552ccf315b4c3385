# The benchmark sweep (docs/baselines.md):
#   python recipes/benchmark.py tasks=[halfcheetah-medium,hopper-medium,walker2d-medium] \
#       algos=[maple,mopo,iql,cql,td3bc,bc] seeds=[0,1,2] budget=cpu root=DIR
# Jobs run through a hydra launcher: joblib here (n_jobs in parallel, one torch thread each);
# hydra/launcher=submitit_slurm or hydra/launcher=ray on clusters (their plugins are extras).
defaults:
  - budget: cpu
  - override hydra/launcher: joblib
  - override hydra/help: recipe
  - _self_
tasks: [halfcheetah-medium, hopper-medium, walker2d-medium]
algos: [maple, mopo, iql, cql, td3bc, bc]
seeds: [0, 1, 2]
root: outputs/benchmark
dataset_dir: null       # null: <root>/datasets; missing datasets are collected there
dataset_size: null      # null: the budget's dataset_size (smoke 2,000; cpu and paper 200,000)
dataset_seed: 0
n_jobs: 2               # parallel jobs of the joblib launcher
threads: 1              # torch/OpenMP threads per job; keep n_jobs x threads <= the cores
report: true            # write <root>/report (python -m torchrl_maple.report) at the end
stage: plan             # internal: plan (the driver) | job (one job, run by the launcher)
plan: null              # internal: the plan file of a stage
job: null               # internal: the index of the job in the plan
hydra:
  run:
    dir: ${root}/.benchmark/driver
  sweep:
    dir: ${root}/.benchmark/launcher
    subdir: ${hydra.job.num}
