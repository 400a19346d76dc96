# @package _global_
# One cell of the paper's Table III, LB: label blending (the paper's), no label warping:  python train.py experiment=lb
head:
  blend: label
loss:
  weights:
    warp: 0.0
