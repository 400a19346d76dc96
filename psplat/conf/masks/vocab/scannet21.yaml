# The 21 reduced ScanNet classes of Panoptic Lifting (names and thing/stuff from
# psplat/masks/tables/scannet21.csv, their scannet_reduced_things.csv).
name: scannet21
table: scannet21
# Grounding DINO prompts (default: the class name; [] = never prompted).
prompts:
  refridgerator: [refrigerator]
  television: [television, tv]
  shelves: [shelf]
  otherprop: []
