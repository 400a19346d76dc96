# Top-level config: one group per concern. Override on the command line, e.g.
#   python train.py base=2dgs head.blend=feature trainer=fast logger=csv
defaults:
  - data: synthetic
  - mask_repair: default  # pseudo-mask repair before training, for every layout (conf/mask_repair/)
  - base: surfel          # LI-GS-style surfels (the paper's) | 3dgs | 2dgs
  - densify: default      # @package base.densify (conf/densify/)
  - rasterizer: torch
  - head: panoptic        # label blending, local attention (the paper's); head=none: appearance only
  - loss: default         # includes the label-warping loss (the paper's)
  - eval: default
  - trainer: default
  - appearance: none      # per-image exposure compensation: none | gain | affine (conf/appearance/)
  - logger: wandb
  - _self_
  # A documented bundle of overrides (conf/experiment/): a recipe such as experiment=fast, one
  # cell of an ablation table (experiment=fb|lb|lb_wp), or a sweep (-m experiment=blending).
  - optional experiment: null

# The layout of this config tree; a run folder saved with an older one is converted when it is
# loaded (psplat/tools/config_upgrade.py), never on the training path.
config_version: 2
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
  # Says which folder is not writable before Hydra's log handler fails on it (psplat/train/run_dir.py).
  callbacks:
    run_dir_check:
      _target_: psplat.train.run_dir.RunDirCheck
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [experiment, seed]
