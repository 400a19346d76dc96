# The embedded procedural room (psplat/data/synthetic/). Generated once from its config and
# cached under cache_dir/<hash of the config>/ in the ScanNet export layout.
name: synthetic
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.synthetic.read
cache_dir: .cache/psplat/scenes
# psplat.data.synthetic.SyntheticSceneConfig (documented there); every value is part of the cache key.
synthetic:
  seed: 0
  width: 160
  height: 120
  num_frames: 80        # every 5th frame (index % 5 == 2) is held out for testing
  hfov_deg: 60.0
  depth_noise: 0.001    # std = depth_noise * z^2 metres
  # The pseudo-mask noise model (psplat.data.pseudo_masks.PseudoMaskNoise).
  noise:
    boundary_jitter_px: 2.0
    thing_flip_rate: 0.10   # thing segments given another thing class
    stuff_flip_rate: 0.05
    thing_miss_rate: 0.05   # segments dropped to void
    stuff_miss_rate: 0.02
    merge_rate: 0.30        # touching same-class instance pairs merged into one segment
  # Off the tuned case (docs/robustness.md): scale the noise, all kinds or one of
  # boundary | flip | miss | merge | depth; view-dependent highlights; per-frame exposure of the
  # training frames; real-sensor depth holes and range. Defaults leave the room as it was.
  noise_scale: 1.0
  noise_kind: all
  specular: 0.0
  exposure_std: 0.0
  depth_hole_rate: 0.0
  depth_max_m: 0.0
  # room: the one furnished room (default) | house: `rooms` of them side by side, the camera
  # walking through them (the scale benchmark's scene, benchmarks/bench_scale.py).
  layout: room
  rooms: 6
root: null
# The generator writes K with psplat's own pixel centres (+0.5); ScanNet files put them at integers.
pixel_centre: half
frame_stride: 1       # keep every n-th frame (capture order)
# [width, height] to resize to; null = the scene's own size (160x120 for the synthetic room).
image_size: null
# Initial Gaussians: back-projected RGB-D pixels of the training frames.
init:
  stride: 1
  max_points: 25000
  fill_holes: false   # depth holes at the frame's max depth (real sensors; docs/robustness.md)
# Held-out frames rendered at each validation (0 = all).
val_frames: 4
