# @package _global_
# The paper's Table III (FB / LB / LB+WP) as a grid of head.blend x loss.weights.warp (its fourth
# cell, FB+WP, is not in the paper's table):
#   python train.py -m experiment=blending [trainer=fast] [hydra/launcher=parallel]
#   python -m psplat.tools.report multirun/<date>/<time>
defaults:
  - override /head: panoptic
experiment_name: blending
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      head.blend: feature,label
      loss.weights.warp: 0.0,1.0
