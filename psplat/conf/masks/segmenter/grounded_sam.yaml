# Grounded-SAM (the paper's masks): text-prompted boxes from Grounding DINO, masks from SAM.
name: grounded_sam
_target_: psplat.masks.grounded_sam.GroundedSam   # called as cls(<this node>, vocab, device)
detector:
  # Hugging Face port of groundingdino_swint_ogc.pth, the checkpoint the PanopticSplatting group's
  # Grounded-SAM script loads (yuxuan1206/PanopticRecon_plus, scripts/groundsam_mask.py).
  model: IDEA-Research/grounding-dino-tiny
  path: null          # local folder (save_pretrained layout); null = the Hugging Face cache
sam:
  model: facebook/sam-vit-huge   # sam_vit_h_4b8939.pth, as in that script
  path: null
box_threshold: 0.25   # the group's README example; their script's default is 0.2
text_threshold: 0.25
max_box_fraction: 0.7 # drop boxes wider AND taller than this share of the image (their rule)
nms_iou: 0.5          # per-class non-maximum suppression; null = off (their script has none)
max_detections: 100   # per frame, after NMS, highest scores first
sam_batch: 32         # boxes per SAM mask-decoder pass
