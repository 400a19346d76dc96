# @package _global_
# The paper's Table III (FB / LB / LB+WP):
#   python train.py -m experiment=blending [trainer=fast] [hydra/launcher=parallel]
#   python -m psplat.tools.report multirun/<date>/<time>
defaults:
  - override /head: panoptic
experiment_name: blending
optimized_metric: test/pq
hydra:
  sweeper:
    params:
      variant: fb,lb,lb_wp
