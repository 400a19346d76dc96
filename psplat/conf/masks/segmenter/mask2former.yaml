# Mask2Former on COCO panoptic, folded into the 21 ScanNet classes as Panoptic Lifting does
# (nihalsid/Mask2Former, mask2former/maskformer_model.py). Needs vocab=scannet21.
name: mask2former
_target_: psplat.masks.mask2former.Mask2FormerScanNet   # called as cls(<this node>, vocab, device)
model:
  # Panoptic Lifting ran maskformer2_swin_large_IN21k_384_bs16_100ep (model_final_f07440.pkl);
  # this is its Hugging Face port.
  model: facebook/mask2former-swin-large-coco-panoptic
  path: null
reduction: coco_to_scannet21   # psplat/masks/tables/<reduction>.csv
object_mask_threshold: 0.8     # MODEL.MASK_FORMER.TEST.OBJECT_MASK_THRESHOLD of their COCO config
overlap_threshold: 0.8         # MODEL.MASK_FORMER.TEST.OVERLAP_THRESHOLD
