# A short schedule for smoke tests and quick ablations.
defaults:
  - default
  - _self_
max_steps: 300
val_every: 150
checkpoint_every: 150
