# A toy base (tests/plugins/toy.py): round Gaussians.
name: toy
params:
  _target_: tests.plugins.toy.IsotropicGaussians
  radius: 0.05
  lr: 1.0e-3
