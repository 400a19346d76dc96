# @package _global_
# One cell of the paper's Table III, FB: feature blending, no label warping:  python train.py experiment=fb
head:
  blend: feature
loss:
  weights:
    warp: 0.0
