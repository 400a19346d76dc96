# The embedded procedural room (psplat/data/synthetic.py). Generated once from its config and
# cached under cache_dir/<hash of the config>/ in the ScanNet export layout.
kind: synthetic
cache_dir: .cache/psplat/scenes
# Overrides of psplat.data.synthetic.SyntheticSceneConfig (e.g. width, height, num_frames, seed).
synthetic: {}
root: null
# [width, height] to resize to; null = the scene's own size (160x120 for the synthetic room).
image_size: null
# Initial Gaussians: back-projected RGB-D pixels of the training frames.
init:
  stride: 1
  max_points: 25000
# Held-out frames rendered at each validation (0 = all).
val_frames: 4
