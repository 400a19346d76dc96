# A ScanNet scene exported with the official SensReader (color/ depth/ pose/ intrinsic/), plus
# pseudo_semantic/ pseudo_instance/ (your 2D segmenter's masks) and, for evaluation,
# gt_semantic/ gt_instance/ and classes.json. Point data.root at the scene folder.
kind: scannet
cache_dir: null
synthetic: {}
root: ???
# ScanNet colour is 1296x968 and depth 640x480: train at a manageable size.
image_size: [320, 240]
init:
  stride: 4
  max_points: 100000
val_frames: 4
