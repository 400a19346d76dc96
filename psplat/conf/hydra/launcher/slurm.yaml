# Submit the jobs of a sweep to a SLURM cluster (hydra-submitit-launcher):
#   python train.py -m experiment=bases hydra/launcher=slurm hydra.launcher.partition=gpu rasterizer=gsplat
# Adjust partition, time and resources to your cluster; logs go to the sweep folder's .submitit/.
defaults:
  - submitit_slurm
partition: null
timeout_min: 120
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
array_parallelism: 16
