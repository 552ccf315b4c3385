# @package hydra
# One output layout for every recipe: outputs/<recipe>/<time>/ (sweeps: multirun/<recipe>/<time>/<n>/).
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
