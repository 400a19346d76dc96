"""Where the segmenters' outputs land in the frame: stub models with planted outputs go through
the real pre-processing and the wrappers' resizing, cropping and box scaling."""

from types import SimpleNamespace

import numpy as np
import torch
from omegaconf import OmegaConf

from psplat.masks.cli import compose_config
from psplat.masks.reduction import coco_reduction
from psplat.masks.vocab import vocabulary_from_config

BIG = 30.0
COCO = coco_reduction()[1]


def test_mask2former_crops_the_processors_padding(mask2former_dir):
    from psplat.masks.mask2former import Mask2FormerScanNet

    cfg = compose_config(["scene=x", "segmenter=mask2former", f"segmenter.model.path={mask2former_dir}"])
    seg = Mask2FormerScanNet(cfg.segmenter, vocabulary_from_config(cfg.vocab), torch.device("cpu"))
    seen = {}

    def stub(pixel_values, pixel_mask):
        # A landscape 36x72 and a portrait 72x36 frame: resized to 64x96 and 96x64 (shortest edge
        # 64, longest 96, multiples of 32) and padded into one 96x96 batch.
        b, (h, w) = pixel_values.shape[0], pixel_values.shape[-2:]
        seen["shape"] = (h, w)
        seen["valid"] = [(int(m.any(1).sum()), int(m.any(0).sum())) for m in pixel_mask]
        cls = torch.full((b, 2, 134), -BIG)
        cls[:, 0, COCO.index("wall-other-merged")] = BIG   # -> wall (1)
        cls[:, 1, COCO.index("rug-merged")] = BIG          # -> floor (2)
        masks = torch.full((b, 2, h // 4, w // 4), -BIG)
        for i, (vh, vw) in enumerate(seen["valid"]):
            rows = vh // 4                        # mask rows that show the image
            masks[i, 0, : rows // 2, : vw // 4] = BIG         # wall: top half of the image
            masks[i, 1, rows // 2: rows, : vw // 4] = BIG     # floor: bottom half; padding: none
        return SimpleNamespace(class_queries_logits=cls, masks_queries_logits=masks)

    seg.model = stub
    out = seg([np.zeros((36, 72, 3), np.uint8), np.zeros((72, 36, 3), np.uint8)])
    assert seen == {"shape": (96, 96), "valid": [(64, 96), (96, 64)]}
    for (sem, inst), h in zip(out, (36, 72)):
        assert sem.shape[0] == h and not inst.any()
        half = h // 2  # the boundary, +-1 row for the bilinear upsampling
        assert (sem[: half - 1] == 1).all() and (sem[half + 1:] == 2).all()
    (sem_small, _), = seg([np.zeros((36, 72, 3), np.uint8)], label_size=(36, 18))
    assert sem_small.shape == (18, 36) and (sem_small[:8] == 1).all() and (sem_small[10:] == 2).all()


def test_grounding_dino_boxes_become_pixel_boxes_and_classes(grounded_sam_dir):
    from psplat.masks.grounded_sam import GroundedSam

    cfg = compose_config(["scene=x", f"model_path={grounded_sam_dir}"])
    cfg.segmenter.detector.path = str(grounded_sam_dir / "detector")
    cfg.segmenter.sam.path = str(grounded_sam_dir / "sam")
    vocab = vocabulary_from_config(OmegaConf.create(
        {"name": "t", "classes": [{"name": "wall", "thing": False}, {"name": "chair", "thing": True},
                                  {"name": "table", "thing": True}]}))
    seg = GroundedSam(cfg.segmenter, vocab, torch.device("cpu"))
    (caption, span_map, prompt_class), = seg.captions
    assert caption == "wall . chair . table ." and prompt_class.tolist() == [1, 2, 3]
    chair_token = int(span_map[1].nonzero()[0])

    def stub(**inputs):
        b, t = inputs["input_ids"].shape
        logits = torch.full((b, 3, 16), -BIG)
        logits[:, 0, chair_token] = 2.0    # chair, p = 0.88
        logits[:, 1, chair_token] = -2.0   # p = 0.12: under both thresholds
        logits[:, 2, chair_token] = 1.0    # chair again, overlapping query 0 -> NMS
        boxes = torch.tensor([[0.25, 0.5, 0.5, 0.5], [0.5, 0.5, 0.2, 0.2], [0.26, 0.5, 0.5, 0.5]])
        return SimpleNamespace(logits=logits, pred_boxes=boxes.expand(b, 3, 4))

    seg.detector = stub
    (boxes, classes, scores), = seg._detect([np.zeros((40, 80, 3), np.uint8)])
    torch.testing.assert_close(boxes, torch.tensor([[0.0, 10.0, 40.0, 30.0]]))  # W 80, H 40
    assert classes.tolist() == [2] and scores.tolist() == [torch.sigmoid(torch.tensor(2.0)).item()]
