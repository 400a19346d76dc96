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
sharpest_of: 0                # n > 1: keep the sharpest frame of every n (Panoptic Lifting's blur score)
init:
  stride: 2
  max_points: 50000
  random_points: 20000        # without depth and without COLMAP points
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
