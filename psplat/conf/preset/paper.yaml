# @package _global_
# The paper's method (default): LI-GS-style surfels, label blending, local attention and the
# label-warping loss. Command-line overrides (base=..., loss.weights.warp=0) still win, and
# variant=/experiment= apply after it.
defaults:
  - override /base: surfel
head:
  blend: label
  attention: local
loss:
  weights:
    warp: 1.0
