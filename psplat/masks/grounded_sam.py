"""Grounded-SAM through transformers: Grounding DINO boxes from text prompts, SAM masks.

The post-processing is in `detection` (pure functions); this module only runs the models.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from psplat.masks.detection import (
    caption_for,
    drop_large_boxes,
    nms_per_class,
    paint_by_score,
    select_detections,
    token_span_map,
)
from psplat.masks.models import load_pretrained, require_transformers
from psplat.masks.vocab import Vocabulary


def chunk_prompts(token_counts: list[int], max_tokens: int) -> list[list[int]]:
    """Split prompts (token count each) into captions of at most max_tokens tokens.

    A caption costs [CLS] + [SEP] + the prompts' tokens + one "." per prompt; Grounding DINO's
    text branch holds max_text_len (256) tokens, so 100 classes need several captions.
    """
    chunks, current, used = [], [], 2
    for i, n in enumerate(token_counts):
        if n + 3 > max_tokens:
            raise ValueError(f"prompt {i} has {n} tokens; a caption holds at most {max_tokens}")
        if current and used + n + 1 > max_tokens:
            chunks.append(current)
            current, used = [], 2
        current.append(i)
        used += n + 1
    if current:
        chunks.append(current)
    return chunks


class GroundedSam:
    """images (list of [H, W, 3] uint8) -> list of (semantic, instance) [H, W] int64 maps."""

    @staticmethod
    def check_vocabulary(vocab: Vocabulary) -> None:
        """Any vocabulary with prompts works (checked when the captions are built)."""

    @staticmethod
    def use_model_path(cfg, root: Path) -> None:
        """model_path=DIR: DIR/detector and DIR/sam."""
        cfg.detector.path, cfg.sam.path = str(root / "detector"), str(root / "sam")

    def __init__(self, cfg, vocab: Vocabulary, device: torch.device):
        tf = require_transformers()
        self.cfg, self.device, self.vocab = cfg, device, vocab
        det_path, sam_path = cfg.detector.get("path"), cfg.sam.get("path")
        self.detector = load_pretrained(tf.GroundingDinoForObjectDetection, cfg.detector.model,
                                        det_path, "segmenter.detector.path").to(device).eval()
        self.det_processor = load_pretrained(tf.AutoProcessor, cfg.detector.model, det_path,
                                             "segmenter.detector.path")
        self.sam = load_pretrained(tf.SamModel, cfg.sam.model, sam_path, "segmenter.sam.path"
                                   ).to(device).eval()
        self.sam_processor = load_pretrained(tf.SamProcessor, cfg.sam.model, sam_path,
                                             "segmenter.sam.path")
        self.thing_flags = vocab.thing_flags
        self.captions = self._captions(vocab.prompt_list())

    def _captions(self, prompts: list[tuple[str, int]]) -> list[tuple[str, Tensor, Tensor]]:
        """-> [(caption, span_map [P, T], class id per prompt [P])] covering every prompt."""
        if not prompts:
            raise ValueError(f"vocabulary {self.vocab.name!r} has no prompts for Grounding DINO")
        tok = self.det_processor.tokenizer
        counts = [len(tok(p, add_special_tokens=False)["input_ids"]) for p, _ in prompts]
        max_tokens = int(self.detector.config.max_text_len)
        out = []
        for chunk in chunk_prompts(counts, max_tokens):
            texts = [prompts[i][0] for i in chunk]
            caption, spans = caption_for(texts)
            enc = tok(caption, return_offsets_mapping=True)
            if len(enc["input_ids"]) > max_tokens:
                raise ValueError(f"caption {caption!r} tokenises to {len(enc['input_ids'])} tokens, "
                                 f"over Grounding DINO's max_text_len {max_tokens}")
            out.append((caption, token_span_map(torch.tensor(enc["offset_mapping"]), spans),
                        torch.tensor([prompts[i][1] for i in chunk])))
        return out

    @torch.no_grad()
    def _detect(self, images: list[np.ndarray]) -> list[tuple[Tensor, Tensor, Tensor]]:
        """-> per image (boxes [N, 4] xyxy pixels, class ids [N], scores [N]) after thresholds."""
        cfg = self.cfg
        found = [([], [], []) for _ in images]
        for caption, span_map, prompt_class in self.captions:
            inputs = self.det_processor(images=images, text=[caption] * len(images),
                                        return_tensors="pt").to(self.device)
            out = self.detector(**inputs)
            tokens = inputs["input_ids"].shape[1]
            if tokens != span_map.shape[1]:
                raise RuntimeError(f"caption tokenised to {tokens} tokens in the batch but "
                                   f"{span_map.shape[1]} alone: {caption!r}")
            probs = out.logits.sigmoid()[..., :tokens].float().cpu()
            boxes = out.pred_boxes.float().cpu()  # [B, Q, 4] cx cy w h, relative to the image
            for b, image in enumerate(images):
                idx, classes, scores = select_detections(probs[b], span_map, prompt_class,
                                                         cfg.box_threshold, cfg.text_threshold)
                h, w = image.shape[:2]
                cx, cy, bw, bh = boxes[b, idx].unbind(-1)
                xyxy = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], -1)
                found[b][0].append(xyxy * torch.tensor([w, h, w, h], dtype=xyxy.dtype))
                found[b][1].append(classes)
                found[b][2].append(scores)
        result = []
        for (boxes, classes, scores), image in zip(found, images):
            boxes, classes, scores = torch.cat(boxes), torch.cat(classes), torch.cat(scores)
            keep = drop_large_boxes(boxes, image.shape[1], image.shape[0], cfg.max_box_fraction)
            boxes, classes, scores = boxes[keep], classes[keep], scores[keep]
            if cfg.get("nms_iou") is not None and len(scores):
                keep = nms_per_class(boxes, scores, classes, float(cfg.nms_iou))
            else:
                keep = torch.argsort(scores, descending=True, stable=True)
            keep = keep[: int(cfg.max_detections)]
            result.append((boxes[keep], classes[keep], scores[keep]))
        return result

    @torch.no_grad()
    def _masks(self, images: list[np.ndarray], detections) -> list[Tensor]:
        """SAM masks [N, H, W] bool per image, one per box (image encoder batched over frames)."""
        inputs = self.sam_processor(images=images, return_tensors="pt")
        embeddings = self.sam.get_image_embeddings(inputs["pixel_values"].to(self.device))
        out = []
        for b, (boxes, _, _) in enumerate(detections):
            h, w = images[b].shape[:2]
            if len(boxes) == 0:
                out.append(torch.zeros(0, h, w, dtype=torch.bool))
                continue
            original = inputs["original_sizes"][b:b + 1]
            reshaped = inputs["reshaped_input_sizes"][b:b + 1]
            sam_boxes = to_sam_boxes(boxes, original[0], reshaped[0])
            masks = []
            for start in range(0, len(boxes), int(self.cfg.sam_batch)):
                chunk = sam_boxes[start:start + int(self.cfg.sam_batch)][None].to(self.device)
                pred = self.sam(image_embeddings=embeddings[b:b + 1], input_boxes=chunk,
                                multimask_output=False).pred_masks
                masks.append(self.sam_processor.post_process_masks(pred.cpu(), original, reshaped)[0][:, 0])
            out.append(torch.cat(masks).bool())
        return out

    def __call__(self, images: list[np.ndarray], label_size: tuple[int, int] | None = None
                 ) -> list[tuple[Tensor, Tensor]]:
        detections = self._detect(images)
        masks = self._masks(images, detections)
        out = []
        for (boxes, classes, scores), m in zip(detections, masks):
            sem, inst = paint_by_score(m, scores, classes, self.thing_flags)
            out.append(resize_labels(sem, inst, label_size))
        return out


def to_sam_boxes(boxes: Tensor, original_size: Tensor, reshaped_size: Tensor) -> Tensor:
    """boxes [N, 4] xyxy in original pixels -> SAM input coordinates (its resized frame).

    What SamProcessor does to input_boxes (sizes are (height, width)), done here so one image
    embedding, computed for the whole batch, serves every box.
    """
    sx = float(reshaped_size[1]) / float(original_size[1])
    sy = float(reshaped_size[0]) / float(original_size[0])
    return boxes.float() * torch.tensor([sx, sy, sx, sy])


def resize_labels(sem: Tensor, inst: Tensor, size: tuple[int, int] | None) -> tuple[Tensor, Tensor]:
    """Nearest-neighbour resize of both maps to size = (width, height); None keeps them."""
    if size is None or (sem.shape[1], sem.shape[0]) == tuple(size):
        return sem, inst
    both = torch.stack([sem, inst])[None].float()
    both = F.interpolate(both, size=(size[1], size[0]), mode="nearest-exact")[0].long()
    return both[0], both[1]
