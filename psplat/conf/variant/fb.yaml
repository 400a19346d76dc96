# @package _global_
# Table III row "FB": feature blending, no label warping.
head:
  blend: feature
loss:
  weights:
    warp: 0.0
