# A nerfstudio / Instant-NGP transforms.json (OpenGL camera axes, converted) + images, masks by
# image stem; depth from depth_file_path or depth/ (uint16 mm), optional.  docs/data.md.
name: nerfstudio
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.nerfstudio.read
cache_dir: null
synthetic: {}
root: ???
transforms: transforms.json
image_size: null
use_depth: null
frame_stride: 1
sharpest_of: 0                # n > 1: keep the sharpest frame of every n (Panoptic Lifting's blur score)
init:
  stride: 2
  max_points: 50000
  random_points: 20000
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
