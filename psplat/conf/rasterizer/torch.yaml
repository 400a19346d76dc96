# Pure-torch reference rasterizer: runs on CPU (and CUDA), differentiable.
# One node per primitive it draws (for_<base's primitive>), each a Hydra _target_ with that
# rasterizer's own options (rasterizer.for_3dgs.eps2d=0.1, rasterizer.for_2dgs.depth_mode=median).
# The values are the classes' defaults (tests/test_configs.py keeps them equal).
name: torch
for_3dgs:
  _target_: psplat.rasterizers.torch_3dgs.TorchRasterizer
  eps2d: 0.3                # low-pass added to the 2D covariance (pixels^2)
  chunk_size: 2097152       # fragments per chunk (memory bound)
  analytic_backward: true   # false: autograd through the per-fragment work (a cross-check)
  kernel: auto              # see psplat/rasterizers/torch_3dgs.py
  projection: null          # the EWA projection's kernel; null = the same as `kernel`
for_2dgs:
  _target_: psplat.rasterizers.torch_2dgs.Torch2DGSRasterizer
  chunk_size: 2097152
  depth_mode: surface       # see psplat/rasterizers/torch_2dgs.py (DEPTH_MODES)
  analytic_backward: true
