# Per-training-image RGB gain, estimated in closed form at each visit (least squares between the
# render and the image), centred over the training images; off at test time and for the labels
# (psplat/appearance.py). Needs no learning rate: suits short schedules.
kind: gain
momentum: 0.5   # running average of the per-visit estimates
