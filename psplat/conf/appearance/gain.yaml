# Per-training-image RGB gain, estimated in closed form at each visit (least squares between the
# render and the image, clipped pixels left out), centred over the training images; off at test
# time and for the labels (psplat/model/appearance.py). Needs no learning rate: suits short schedules.
kind: gain
momentum: 0.5   # weight of the running estimate against each visit's (1 = keep the prior)
# views: start from the RGB-D overlap of the training views before training
# (psplat/multiview/exposure.py), which also sets the initial Gaussians' colours at the common
# exposure (room 0, seed 0: 27.5 -> 28.2 dB held-out, docs/robustness.md); none: each gain
# starts from its first visit (what a scene without depth gets either way)
prior: views
