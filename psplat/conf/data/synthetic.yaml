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
root: null
# The generator writes K with psplat's own pixel centres (+0.5); ScanNet files put them at integers.
pixel_centre: half
frame_stride: 1       # keep every n-th frame (capture order)
mask_depth_tol: 0.1  # pseudo-mask pixels off their segment's local depth by > this (relative) -> void (training input only); null = off (psplat/mask_repair/depth_check.py, docs/data.md)
mask_depth_window: 21  # the box (pixels) of that local depth
mask_segment_vote: 16  # training pseudo segments (a thing instance, or one stuff class of a frame) that the other views contradict take the class they vote for, from this many neighbour views (needs depth); null = off (psplat/mask_repair/segment_vote.py, docs/data.md)
mask_segment_vote_own_share: 0.25  # ... when at most this share of the votes of its kind are for its own class
mask_segment_vote_new_share: 0.5  # ... and at least this share for the new one
mask_segment_split: 32  # training thing segments that the other views hold apart (two touching objects merged by the segmenter) are split, from this many neighbour views (needs depth); null = off (psplat/mask_repair/segment_split.py, docs/data.md)
mask_segment_split_threshold: 0.9  # ... the share rule (when the key below is null): parts together in more than this share of their views stay one object
mask_segment_split_min_apart_views: 2  # ... parts that fewer than this many views hold apart (draw a line between) stay one object; null = the share rule above
mask_vote_views: null  # training pseudo labels -> their majority over this many neighbour views that see each pixel's 3D point; null = off (psplat/mask_repair/view_vote.py, docs/data.md)
mask_vote_depth_tol: 0.03  # a neighbour votes where its depth agrees with the point's within this (relative)
# [width, height] to resize to; null = the scene's own size (160x120 for the synthetic room).
image_size: null
# Initial Gaussians: back-projected RGB-D pixels of the training frames.
init:
  stride: 1
  max_points: 25000
  fill_holes: false   # depth holes at the frame's max depth (real sensors; docs/robustness.md)
# Held-out frames rendered at each validation (0 = all).
val_frames: 4
