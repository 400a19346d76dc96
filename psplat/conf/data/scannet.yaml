# A ScanNet scene exported with the official SensReader (color/ depth/ pose/ intrinsic/), plus
# pseudo_semantic/ pseudo_instance/ (your 2D segmenter's masks) and, for evaluation,
# gt_semantic/ gt_instance/ and classes.json. Point data.root at the scene folder.
name: scannet
reader:                       # the layout's reader (Hydra _target_), called as read(<this data node>) -> SceneData
  _target_: psplat.data.readers.scannet.read
cache_dir: null
synthetic: {}
root: ???
# ScanNet colour is 1296x968 and depth 640x480: train at a manageable size.
image_size: [320, 240]
# intrinsic_color.txt of ScanNet's SensReader puts pixel centres at integers (OpenCV); psplat
# renders them at +0.5, so cx, cy get + 0.5 ("half": the file already uses +0.5 centres).
pixel_centre: integer
lower_res_maps: true  # depth (640x480) smaller than colour (1296x968), same aspect: nearest resize
frame_stride: 1       # keep every n-th frame (ScanNet scenes hold 2-6k)
init:
  stride: 4
  max_points: 100000
sh_degree: 3                  # the base's SH degree here (base.params.sh_degree follows it): real captures are view-dependent
val_frames: 4
