# SLURM through Hydra's submitit launcher (extra: pip install -e ".[slurm]"). Configured, not tested
# on this project's machines. One array job per multirun; every job writes its own run directory and,
# when SLURM requeues it (timeout, preemption), continues from the checkpoint there (auto_resume).
#   python train.py -m +experiment=fig12_learning_curves preset=paper device=cuda hydra/launcher=slurm \
#       hydra.launcher.partition=gpu hydra.launcher.timeout_min=600
defaults:
  - submitit_slurm

partition: null          # your cluster's partition (sbatch --partition)
timeout_min: 240         # per job (sbatch --time)
gpus_per_node: 1         # sbatch --gpus-per-node; 0 for CPU-only jobs (then device=cpu)
cpus_per_task: 4         # torch CPU threads and the env's batched ops
tasks_per_node: 1
nodes: 1
mem_gb: 16
array_parallelism: 64    # jobs of the array running at once (sbatch --array=...%N)
max_num_timeout: 3       # requeues after a timeout before giving up
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
