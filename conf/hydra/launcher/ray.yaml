# Ray through Hydra's Ray launcher (extra: pip install -e ".[ray]"). Configured, not tested on this
# project's machines. Connects to a running Ray cluster (ray start --head ...) or, with
# hydra.launcher.ray.init.address=null, starts a local one; one Ray task per job.
#   python train.py -m +experiment=fig09_quantiles preset=paper hydra/launcher=ray
defaults:
  - ray

ray:
  init:
    address: auto        # a running cluster; null starts a local Ray
  remote:
    num_cpus: 2          # per job
    num_gpus: 0          # 1 with device=cuda
