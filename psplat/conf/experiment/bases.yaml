# @package _global_
# The paper's Table II (robustness over Gaussian bases):
#   python train.py -m experiment=bases [trainer=fast] [hydra/launcher=parallel]
defaults:
  - override /head: panoptic
experiment_name: bases
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      base: 3dgs,2dgs,surfel
