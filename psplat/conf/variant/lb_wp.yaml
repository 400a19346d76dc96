# @package _global_
# Table III row "LB+WP": label blending with the label warping loss.
head:
  blend: label
loss:
  weights:
    warp: 1.0
