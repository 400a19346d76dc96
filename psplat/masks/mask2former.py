"""Mask2Former (COCO panoptic) through transformers, reduced to ScanNet's 21 classes."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.masks.models import load_pretrained, require_transformers
from psplat.masks.reduction import coco_reduction, kept_queries, reduced_panoptic
from psplat.masks.vocab import Vocabulary, VocabularyError, vocabulary_from_config


class Mask2FormerScanNet:
    """images (list of [H, W, 3] uint8) -> list of (semantic, instance) [H, W] int64 maps."""

    @staticmethod
    def check_vocabulary(vocab: Vocabulary) -> None:
        """Labels exactly the 21 reduced ScanNet classes (Panoptic Lifting's reduction)."""
        reference = vocabulary_from_config({"name": "scannet21", "table": "scannet21"})
        if [(c.name, c.thing) for c in vocab.classes] != [(c.name, c.thing) for c in reference.classes]:
            raise VocabularyError(f"segmenter=mask2former labels the 21 reduced ScanNet classes "
                                  f"(tables/scannet21.csv), not vocabulary {vocab.name!r}: use vocab=scannet21")

    @staticmethod
    def use_model_path(cfg, root: Path) -> None:
        """model_path=DIR: the model folder itself."""
        cfg.model.path = str(root)

    def __init__(self, cfg, vocab: Vocabulary, device: torch.device):
        tf = require_transformers()
        self.cfg, self.device = cfg, device
        path = cfg.model.get("path")
        self.model = load_pretrained(tf.Mask2FormerForUniversalSegmentation, cfg.model.model, path,
                                     "segmenter.model.path").to(device).eval()
        self.processor = load_pretrained(tf.AutoImageProcessor, cfg.model.model, path,
                                         "segmenter.model.path")
        self.coco_to_reduced, coco_names = coco_reduction(cfg.reduction)
        self.thing_flags = vocab.thing_flags
        if int(self.coco_to_reduced.max()) >= len(self.thing_flags):
            raise ValueError(f"tables/{cfg.reduction}.csv maps to class ids beyond vocabulary "
                             f"{vocab.name!r} ({len(self.thing_flags) - 1} classes)")
        labels = self.model.config.id2label
        if len(labels) != len(coco_names):
            raise ValueError(f"{cfg.model.model}: the model has {len(labels)} classes but "
                             f"tables/{cfg.reduction}.csv reduces {len(coco_names)} COCO-panoptic ones; "
                             "use a COCO-panoptic Mask2Former checkpoint")
        differ = [i for i in range(len(coco_names))
                  if str(labels[i]).replace("-", " ") != coco_names[i].replace("-", " ")]
        if differ:  # checkpoints rename a few classes ("door-stuff" -> "door"): the order is what counts
            warnings.warn(f"{cfg.model.model}: {len(differ)} class names differ from the reduction "
                          f"table (first: {labels[differ[0]]!r} vs {coco_names[differ[0]]!r}); the "
                          "table is applied by class index", stacklevel=2)

    @torch.no_grad()
    def __call__(self, images: list[np.ndarray], label_size: tuple[int, int] | None = None
                 ) -> list[tuple[Tensor, Tensor]]:
        inputs = self.processor(images=images, return_tensors="pt")
        pixel_values = inputs["pixel_values"].to(self.device)
        pixel_mask = inputs.get("pixel_mask")
        out = self.model(pixel_values=pixel_values,
                         pixel_mask=None if pixel_mask is None else pixel_mask.to(self.device))
        padded = pixel_values.shape[-2:]
        result = []
        for b, image in enumerate(images):
            h, w = image.shape[:2]
            size = (h, w) if label_size is None else (label_size[1], label_size[0])
            class_logits = out.class_queries_logits[b].float().cpu()
            # Only queries that pass the class tests can paint: upsample just those (the result is
            # the same, reduced_panoptic judges each query on its own; memory is not).
            keep, _, _ = kept_queries(class_logits, self.coco_to_reduced, len(self.thing_flags),
                                      self.cfg.object_mask_threshold)
            if not keep.any():
                result.append((torch.zeros(size, dtype=torch.long), torch.zeros(size, dtype=torch.long)))
                continue
            class_logits = class_logits[keep]
            # As detectron2's sem_seg_postprocess: upsample to the padded input, crop the image
            # part (the processor pads at the bottom/right), resize to the output size.
            logits = F.interpolate(out.masks_queries_logits[b:b + 1, keep.to(self.device)].float(),
                                   size=padded, mode="bilinear", align_corners=False)
            if pixel_mask is not None:
                valid = pixel_mask[b].bool()
                vh, vw = int(valid.any(1).sum()), int(valid.any(0).sum())
                logits = logits[..., :vh, :vw]
            logits = F.interpolate(logits, size=size, mode="bilinear", align_corners=False)[0]
            sem, inst = reduced_panoptic(class_logits, logits.cpu(),
                                         self.coco_to_reduced, self.thing_flags,
                                         self.cfg.object_mask_threshold, self.cfg.overlap_threshold)
            result.append((sem, inst))
        return result
