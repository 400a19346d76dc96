# A toy data layout (tests/plugins/toy_reader.py): the synthetic room's options, its own reader.
defaults:
  - synthetic
  - _self_
name: toy
reader:
  _target_: tests.plugins.toy_reader.read
train_stride: 2
