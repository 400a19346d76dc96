# Run the jobs of a sweep in parallel on this machine (hydra-joblib-launcher):
#   python train.py -m experiment=blending hydra/launcher=parallel
# Each job is its own process, so per-run peak memory figures stay separate. With n_jobs
# processes on a small machine, also set trainer.num_threads to cores / n_jobs.
defaults:
  - joblib
n_jobs: 2
backend: loky
