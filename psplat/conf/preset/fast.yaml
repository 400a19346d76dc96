# @package _global_
# The former default: 3DGS ellipsoids, label blending, local attention, no label warping
# (about half the step time of preset=paper on a CPU).
defaults:
  - override /base: 3dgs
head:
  blend: label
  attention: local
loss:
  weights:
    warp: 0.0
