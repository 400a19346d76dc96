"""Query anchors from pseudo masks: planted masks at known depths, planted clusters."""

from types import SimpleNamespace

import pytest
import torch

from psplat.heads.query_init import kmeans_centres, pseudo_mask_centres


def _scene(frames):
    """frames: list of (depth [H, W], semantic [H, W], instance [H, W], c2w [4, 4])."""
    h, w = frames[0][0].shape
    K = torch.tensor([[50.0, 0, w / 2], [0, 50.0, h / 2], [0, 0, 1]])
    return SimpleNamespace(
        height=h, width=w, K=K.expand(len(frames), 3, 3),
        depths=torch.stack([f[0] for f in frames]), pseudo_semantic=torch.stack([f[1] for f in frames]),
        pseudo_instance=torch.stack([f[2] for f in frames]), c2w=torch.stack([f[3] for f in frames]))


def test_mask_centres_are_the_back_projected_mask_medians():
    h, w, thing, stuff = 20, 30, 5, 1
    depth = torch.full((h, w), 2.0)
    sem = torch.full((h, w), stuff)
    inst = torch.zeros(h, w, dtype=torch.long)
    sem[4:9, 10:15] = thing  # a 5 x 5 thing mask centred on pixel (v, u) = (6, 12)
    inst[4:9, 10:15] = 7
    sem[12:18, 0:8] = stuff  # a stuff region with an instance id: not a thing, ignored
    inst[12:18, 0:8] = 2
    inst[0, 0] = 9  # a 1-pixel thing mask: below min_pixels
    sem[0, 0] = thing
    c2w = torch.eye(4)
    c2w[:3, 3] = torch.tensor([1.0, -2.0, 0.5])
    scene = _scene([(depth, sem, inst, c2w)])

    centres = pseudo_mask_centres(scene, [0], thing_ids=[thing], min_pixels=4)
    # Pixel centre (12.5, 6.5), principal point (15, 10), f = 50, z = 2, then the translation.
    expected = torch.tensor([(12.5 - 15) / 50 * 2 + 1.0, (6.5 - 10) / 50 * 2 - 2.0, 2.0 + 0.5])
    assert centres.shape == (1, 3)
    assert torch.allclose(centres[0], expected, atol=1e-5)


def test_mask_centres_skip_invalid_depth_and_frames_without_things():
    h, w = 10, 10
    sem = torch.full((h, w), 3)
    inst = torch.ones(h, w, dtype=torch.long)
    scene = _scene([(torch.zeros(h, w), sem, inst, torch.eye(4)),
                    (torch.ones(h, w), torch.zeros(h, w, dtype=torch.long), inst, torch.eye(4))])
    assert pseudo_mask_centres(scene, [0, 1], thing_ids=[3]).shape == (0, 3)


def test_kmeans_centres_find_planted_clusters():
    g = torch.Generator().manual_seed(0)
    truth = torch.tensor([[0.0, 0, 0], [3.0, 0, 0], [0.0, 4.0, 1.0]])
    anchors = torch.cat([c + 0.05 * torch.randn(40, 3, generator=g) for c in truth])
    centres = kmeans_centres(anchors, 3, seed=0)
    dist = torch.cdist(truth, centres)
    assert (dist.min(dim=1).values < 0.05).all()
    with pytest.raises(ValueError, match="at least 5 anchors"):
        kmeans_centres(anchors[:4], 5)


def test_unknown_query_init_is_a_clear_error():
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from psplat.data.classes import ClassTable
    from psplat.heads.panoptic import build_panoptic_heads

    conf = Path(__file__).resolve().parents[2] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["head.query_init=voxels"])
    classes = ClassTable.from_json([{"id": 0, "name": "void", "thing": False},
                                    {"id": 1, "name": "chair", "thing": True}])
    with pytest.raises(ValueError, match="head.query_init must be points or masks"):
        build_panoptic_heads(cfg.head, cfg.loss, SimpleNamespace(classes=classes, train_ids=[],
                                                                    pseudo_semantic=torch.zeros(0, 2, 2)))
