# gsplat CUDA kernels (needs a CUDA device; on CPU use rasterizer=torch).
# One node per primitive (for_<base's primitive>), each with its own options; the values are the
# classes' defaults (tests/test_configs.py keeps them equal).
name: gsplat
for_3dgs:
  _target_: psplat.rasterizers.gsplat_backend.GsplatRasterizer
  tile_size: 16
  eps2d: 0.3
  opacity_aware_radii: false
for_2dgs:
  _target_: psplat.rasterizers.gsplat_2dgs_backend.Gsplat2DGSRasterizer
  tile_size: 16
  radius_clip: 0.0
