# A short schedule for smoke runs and quick ablations (one densification round, at step 400).
defaults:
  - default
  - _self_
max_steps: 500
val_every: 250
checkpoint_every: 250
