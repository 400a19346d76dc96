# A toy head (tests/plugins/toy.py): one blended brightness channel.
name: toy
parts:
  brightness:
    _target_: tests.plugins.toy.brightness_head
    feature_lr: 1.0e-2
