# One ScanNet++ scene: data.root=<data>/<scene_id>, data.sensor=iphone (RGB + LiDAR depth) or
# dslr (undistorted images, no depth: Gaussians start from the COLMAP points); docs/data.md.
name: scannetpp
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.scannetpp.read
cache_dir: null
synthetic: {}
root: ???
sensor: iphone
image_size: [320, 240]        # iPhone colour 1920x1440 (depth 256x192); DSLR resized 1752x1168
use_depth: null               # null: iPhone yes, DSLR only if dslr/depth/ exists; false: never
transforms: transforms_undistorted.json   # DSLR cameras under dslr/nerfstudio/
frame_stride: 1
sharpest_of: 0                # n > 1: keep the sharpest frame of every n (Panoptic Lifting's blur score)
init:
  stride: 4
  max_points: 100000
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
