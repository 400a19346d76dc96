# Run the jobs of a sweep as a job array on this machine through submitit's local executor
# (hydra-submitit-launcher, the same plugin as hydra/launcher=slurm): each job its own process,
# logs and pickled results under the sweep folder's .submitit/. A dry run of a cluster sweep:
#   python train.py -m experiment=blending hydra/launcher=local trainer.num_threads=1
defaults:
  - submitit_local
timeout_min: 120
cpus_per_task: 1
gpus_per_node: 0
