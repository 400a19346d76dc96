# @package _global_
# A quicker recipe: 3DGS ellipsoids, label blending, local attention, no label warping (about
# 0.7x the step time of the default on a CPU):  python train.py experiment=fast
defaults:
  - override /base: 3dgs
loss:
  weights:
    warp: 0.0
