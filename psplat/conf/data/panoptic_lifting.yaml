# A scene preprocessed by Panoptic Lifting (color/ depth/ pose/ intrinsic/ m2f_semantics/
# m2f_instance/ rs_semantics/ rs_instance/ segmentation_data.pkl splits.json); docs/data.md.
name: panoptic_lifting
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.panoptic_lifting.read
cache_dir: null
synthetic: {}
root: ???
image_size: [320, 240]
semantics_dir: m2f_semantics   # pseudo masks (Mask2Former); e.g. filtered_semantics
instance_dir: m2f_instance
use_depth: true               # false: train without depth/
frame_stride: 1
sharpest_of: 0                # n > 1: keep the sharpest frame of every n (Panoptic Lifting's blur score)
init:
  stride: 4
  max_points: 100000
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
