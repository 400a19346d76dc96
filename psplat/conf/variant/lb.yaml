# @package _global_
# Table III row "LB": label blending (the paper's), no label warping.
head:
  blend: label
loss:
  weights:
    warp: 0.0
