# A COLMAP sparse model (sparse/0/ or sparse/, pinhole cameras) + images/, masks by image stem;
# depth/ optional (uint16 mm).  Read with pycolmap: pip install 'psplat[colmap]'.  docs/data.md.
name: colmap
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.colmap.read
cache_dir: null
synthetic: {}
root: ???
images_dir: images
image_size: null              # null: the images' own size
use_depth: null               # null: use depth/ when it holds every frame; false: never
frame_stride: 1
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
sharpest_of: 0                # n > 1: keep the sharpest frame of every n (Panoptic Lifting's blur score)
init:
  stride: 2
  max_points: 50000
  random_points: 20000        # without depth and without COLMAP points
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
