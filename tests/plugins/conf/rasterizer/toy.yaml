# A toy rasterizer (tests/plugins/toy_rasterizer.py): one node per primitive it draws.
name: toy
for_3dgs:
  _target_: tests.plugins.toy_rasterizer.CountingRasterizer
  eps2d: 0.3
