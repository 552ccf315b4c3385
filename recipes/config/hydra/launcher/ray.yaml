# A Ray cluster through hydra-ray-launcher (pip install 'torchrl_maple[ray]'): one task per run,
# one CPU each. hydra.launcher.ray.init.address=auto joins a running cluster.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: null
  remote:
    num_cpus: 1
