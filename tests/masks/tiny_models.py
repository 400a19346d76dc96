"""Tiny randomly initialised Grounding DINO, SAM and Mask2Former, built from their configs.

No weights exist on the test machine; these exercise the real loading (save_pretrained ->
from_pretrained), pre-processing and model code with a few thousand parameters each.
"""

from __future__ import annotations

from pathlib import Path

import torch

from psplat.masks.reduction import coco_reduction

SPECIAL = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", "."]


def _swin(out_features):
    from transformers import SwinConfig

    return SwinConfig(image_size=64, patch_size=4, embed_dim=8, depths=[1, 1, 1, 1],
                      num_heads=[1, 1, 1, 1], window_size=2, out_features=out_features)


def save_grounded_sam(root: Path, words: list[str], seed: int = 0) -> Path:
    """-> root holding detector/ and sam/ (the model_path= layout)."""
    from transformers import (
        BertConfig,
        BertTokenizerFast,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessorPil,
        GroundingDinoProcessor,
        SamConfig,
        SamImageProcessorPil,
        SamModel,
        SamProcessor,
    )

    torch.manual_seed(seed)
    vocab = {w: i for i, w in enumerate(dict.fromkeys(SPECIAL + words))}
    text = BertConfig(vocab_size=len(vocab), hidden_size=32, num_hidden_layers=1, num_attention_heads=2,
                      intermediate_size=32, max_position_embeddings=64)
    config = GroundingDinoConfig(backbone_config=_swin(["stage2", "stage3", "stage4"]), text_config=text,
                                 num_queries=12, encoder_layers=1, decoder_layers=2, encoder_ffn_dim=32,
                                 decoder_ffn_dim=32, d_model=32, encoder_attention_heads=2,
                                 decoder_attention_heads=2, num_feature_levels=3, max_text_len=16,
                                 encoder_n_points=1, decoder_n_points=1)
    GroundingDinoForObjectDetection(config).save_pretrained(root / "detector")
    GroundingDinoProcessor(image_processor=GroundingDinoImageProcessorPil(
        size={"shortest_edge": 64, "longest_edge": 96}), tokenizer=BertTokenizerFast(vocab=vocab)
    ).save_pretrained(root / "detector")
    sam = SamConfig(
        vision_config=dict(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32,
                           image_size=64, patch_size=8, output_channels=16, window_size=2,
                           global_attn_indexes=[0], num_pos_feats=8),
        prompt_encoder_config=dict(hidden_size=16, image_size=64, patch_size=8, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=16, num_hidden_layers=1, num_attention_heads=2, mlp_dim=32,
                                 iou_head_hidden_dim=16))
    SamModel(sam).save_pretrained(root / "sam")
    SamProcessor(image_processor=SamImageProcessorPil(size={"longest_edge": 64},
                                                      pad_size={"height": 64, "width": 64})
                 ).save_pretrained(root / "sam")
    return root


def save_mask2former(root: Path, seed: int = 0) -> Path:
    """A 133-class (COCO panoptic) Mask2Former with the table's class names."""
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, Mask2FormerImageProcessorPil

    torch.manual_seed(seed)
    _, names = coco_reduction()
    config = Mask2FormerConfig(backbone_config=_swin(["stage1", "stage2", "stage3", "stage4"]),
                               num_labels=len(names), id2label=dict(enumerate(names)),
                               label2id={n: i for i, n in enumerate(names)}, num_queries=8,
                               hidden_dim=32, mask_feature_size=32, feature_size=32, encoder_layers=1,
                               decoder_layers=2, num_attention_heads=2, dim_feedforward=32,
                               encoder_feedforward_dim=32, common_stride=4)
    Mask2FormerForUniversalSegmentation(config).save_pretrained(root)
    Mask2FormerImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 96}, size_divisor=32
                                 ).save_pretrained(root)
    return root
