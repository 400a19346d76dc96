# @package _global_
# One cell of the paper's Table III, LB+WP: label blending with the label warping loss (the default):  python train.py experiment=lb_wp
head:
  blend: label
loss:
  weights:
    warp: 1.0
