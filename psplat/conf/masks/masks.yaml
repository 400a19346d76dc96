# python -m psplat.masks <scene> segmenter=grounded_sam|mask2former [vocab=scannet21|scannetpp|file]
# Writes <scene>/pseudo_semantic/, pseudo_instance/ (uint16 PNG), classes.json (if absent),
# pseudo_masks.json (the settings) and preview/mosaic.png.
defaults:
  - segmenter: grounded_sam
  - vocab: scannet21
  - _self_

scene: ???            # scene folder in the ScanNet export layout (color/<frame>.jpg|png)
frames: null          # null = every frame, or a list of frame names: frames=[0,10,20] (--frames 0,10,20)
stride: 1             # every stride-th of those frames (--stride N)
overwrite: false      # false: frames whose two PNGs exist are skipped (resume)
batch_size: 4         # frames per forward pass
device: auto          # auto = cuda when present, else cpu; or any torch device (cuda:1)
label_size: null      # [width, height] of the written maps; null = the colour frames' size
# A folder with the weights (no downloads here): for mask2former the model folder, for
# grounded_sam one holding detector/ and sam/. Or set segmenter.*.path; null = the HF cache.
model_path: null
progress: true        # tqdm progress bar
preview:
  frames: 6           # frames drawn in preview/mosaic.png (0 = none)
  columns: 2
  max_width: 320      # pixels per panel
