# Top-level config: one group per concern. Override on the command line, e.g.
#   python train.py base=2dgs head.blend=feature trainer=fast logger=csv
defaults:
  - data: synthetic
  - base: 3dgs
  - densify: default     # @package base.densify (conf/densify/)
  - rasterizer: torch
  - head: panoptic
  - loss: default
  - eval: default
  - trainer: default
  - appearance: none      # per-image exposure compensation: none | affine (conf/appearance/)
  - preset: paper        # paper (surfels + LB + local attention + warp) | fast (3DGS, no warp)
  - logger: wandb
  - variant: null        # one cell of an ablation table (conf/variant/)
  - _self_
  - optional experiment: null

seed: 0
# Set by conf/experiment/*.yaml; names the W&B group of a sweep.
experiment_name: null
# Path of a Lightning checkpoint to resume from (e.g. outputs/<run>/checkpoints/last.ckpt).
resume: null
# Where the run writes; null = the Hydra run folder.
output_dir: null
# The metric train.py returns (what a Hydra sweeper would optimise).
optimized_metric: test/psnr

hydra:
  # Says which folder is not writable before Hydra's log handler fails on it (psplat/train/guard.py).
  callbacks:
    run_dir_check:
      _target_: psplat.train.guard.RunDirCheck
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, seed]
