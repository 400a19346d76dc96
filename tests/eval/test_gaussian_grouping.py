"""eval.gaussian_grouping: split / join queries by their Gaussians' training pseudo segments
(psplat/predict/grouping.py), on planted observations with known answers."""

import pytest
import torch

from psplat.multiview.co_membership import cluster_query, merge_pieces, piece_overlap, segment_edges
from psplat.predict.grouping import QuerySplit, SplitInstanceHead
from tests.eval.tiny_run import train_tiny_run


def _two_objects(merge_share: float, n: int = 60, frames: int = 40, seen: float = 0.8,
                 boundary: float = 0.05, seed: int = 0) -> torch.Tensor:
    """obs [2n, F]: Gaussians 0..n-1 on object A, n..2n-1 on object B.  Per frame each Gaussian is
    seen with probability `seen`; A reads segment 2f, B reads 2f + 1, except in the first
    merge_share of the frames, where the masks merge them (both read 2f); a `boundary` share of
    the observations read the other object's segment (mask boundaries off by a few pixels)."""
    g = torch.Generator().manual_seed(seed)
    f = torch.arange(frames)
    seg_a = (2 * f)[None].expand(n, frames)
    merged = f < round(merge_share * frames)
    seg_b = torch.where(merged, 2 * f, 2 * f + 1)[None].expand(n, frames)
    obs = torch.cat([seg_a, seg_b]).clone()
    swap = torch.rand(obs.shape, generator=g) < boundary
    other = torch.cat([seg_b, seg_a])
    obs[swap] = other[swap]
    obs[torch.rand(obs.shape, generator=g) > seen] = -1
    return obs


@pytest.mark.parametrize("merge_share", [0.0, 0.3, 0.6])
def test_cluster_query_separates_two_objects_the_masks_merge_at_times(merge_share):
    obs = _two_objects(merge_share)
    label = cluster_query(obs, threshold=0.85)
    assert label is not None
    a, b = label[:60], label[60:]
    assert torch.all(a == a[0]) and torch.all(b == b[0]) and a[0] != b[0]


def test_cluster_query_keeps_one_object_and_objects_merged_almost_always():
    one = _two_objects(1.0)  # the masks never separate A and B: one object as far as they can tell
    assert cluster_query(one, threshold=0.85) is None
    # One object with 8% of its observations on a neighbour's segment (ragged boundaries).
    g = torch.Generator().manual_seed(1)
    obs = torch.arange(40)[None].repeat(120, 1)
    noisy = torch.rand(obs.shape, generator=g) < 0.08
    obs[noisy] += 100
    obs[torch.rand(obs.shape, generator=g) > 0.8] = -1
    assert cluster_query(obs, threshold=0.85) is None
    # Too few Gaussians to split at all.
    assert cluster_query(_two_objects(0.0, n=15), threshold=0.85) is None


def test_cluster_query_folds_back_a_piece_that_is_no_one_object():
    """A clean object A (60), a small clean object B (20) and 40 leftovers that read B's segment
    in 30% of the frames and a segment of their own otherwise: the leftovers join B (their best
    big cluster), and B + leftovers share a segment in far fewer than `threshold` of their
    frames, so by the rule that piece is no one object and goes back to the query."""
    g = torch.Generator().manual_seed(3)
    frames = 40
    f = torch.arange(frames)
    a = (3 * f)[None].repeat(60, 1)
    b = (3 * f + 1)[None].repeat(20, 1)
    own = 1000 + torch.randint(0, 10_000, (40, frames), generator=g)
    left = torch.where(torch.rand(40, frames, generator=g) < 0.3, (3 * f + 1)[None], own)
    obs = torch.cat([a, b, left])
    obs[torch.rand(obs.shape, generator=g) > 0.9] = -1
    assert cluster_query(obs, threshold=0.8) is None
    assert cluster_query(obs, threshold=0.8, small_object_affinity=0.5) is None  # leftovers are no small object
    # The same without the leftovers: B is kept as an object of its own.
    label = cluster_query(obs[:80], threshold=0.8)
    assert label is not None and torch.all(label[:60] == 0) and torch.all(label[60:80] == 1)


def test_a_small_object_no_big_cluster_agrees_with_is_kept_with_small_object_affinity():
    """A query over a chair (300 Gaussians) and a box (25, under min_share = 10 % of 325) that
    the masks never put together: by default the box folds into the chair; with
    small_object_affinity it is an object of its own.  A rim of the chair (25 Gaussians that read
    the chair's segment in 85 % of the frames) folds back either way."""
    g = torch.Generator().manual_seed(4)
    frames = 40
    f = torch.arange(frames)
    chair = (2 * f)[None].repeat(300, 1)
    box = (2 * f + 1)[None].repeat(25, 1)
    obs = torch.cat([chair, box])
    obs[torch.rand(obs.shape, generator=g) > 0.9] = -1
    assert cluster_query(obs, threshold=0.92) is None
    label = cluster_query(obs, threshold=0.92, small_object_affinity=0.5)
    assert label is not None and torch.all(label[:300] == 0) and torch.all(label[300:] == 1)
    rim = torch.where(torch.rand(25, frames, generator=g) < 0.85, (2 * f)[None], 5000 + torch.arange(25)[:, None])
    obs = torch.cat([chair, rim])
    obs[torch.rand(obs.shape, generator=g) > 0.9] = -1
    assert cluster_query(obs, threshold=0.92, small_object_affinity=0.5) is None


def test_piece_overlap_equals_brute_force_pair_counts():
    g = torch.Generator().manual_seed(0)
    obs = torch.randint(-1, 3, (30, 7), generator=g)
    piece = torch.randint(-1, 4, (30,), generator=g)
    same, both = piece_overlap(obs, piece, 4)
    ref_same = torch.zeros(4, 4, dtype=torch.float64)
    ref_both = torch.zeros(4, 4, dtype=torch.float64)
    for i in range(30):
        for j in range(30):
            if piece[i] < 0 or piece[j] < 0:
                continue
            for f in range(7):
                if obs[i, f] >= 0 and obs[j, f] >= 0:
                    ref_both[piece[i], piece[j]] += 1
                    ref_same[piece[i], piece[j]] += float(obs[i, f] == obs[j, f])
    assert torch.equal(same, ref_same) and torch.equal(both, ref_both)


def test_merge_pieces_joins_one_object_not_two_nor_other_classes():
    # Pieces 0 and 1: one object (share 0.95); 1 and 2 touching objects (0.6); 3 shares 0.97 with
    # 0 but is another class.  Hand-made pooled counts (symmetric).
    share = torch.tensor([[1.0, 0.95, 0.5, 0.97],
                          [0.95, 1.0, 0.6, 0.5],
                          [0.5, 0.6, 1.0, 0.5],
                          [0.97, 0.5, 0.5, 1.0]], dtype=torch.float64)
    both = torch.full((4, 4), 100.0, dtype=torch.float64)
    group = merge_pieces(share * both, both, torch.tensor([5, 5, 5, 6]), threshold=0.85)
    assert group.tolist() == [0, 0, 2, 3]
    # After joining 0 and 1 the group's share with 2 is pooled: (50 + 60) / 200 = 0.55 -> apart.
    # With a threshold under it, everything of class 5 becomes one object.
    assert merge_pieces(share * both, both, torch.tensor([5, 5, 5, 6]), threshold=0.5).tolist() == [0, 0, 0, 3]

    # Pieces 0 and 1 split from one query are never joined again, whatever their share (0.95):
    # piece 3 (another query) joins piece 0 (0.97), piece 1 can then not join that group either,
    # and joins piece 2 (0.6) instead.
    parent = torch.tensor([0, 0, 1, 2])
    cls = torch.tensor([5, 5, 5, 5])
    assert merge_pieces(share * both, both, cls, threshold=0.5, parent=parent).tolist() == [0, 1, 1, 0]
    assert merge_pieces(share * both, both, cls, threshold=0.5).tolist() == [0, 0, 0, 0]

class _Inner(torch.nn.Module):
    num_queries = 3
    thing_ids = torch.tensor([5])

    def gaussian_channels(self, params, geom, ids):
        return params["labels"][ids]

    def gaussian_instance_labels(self, means, feat):
        return feat


def test_split_head_moves_the_split_gaussians_own_query_to_the_new_column():
    labels = torch.tensor([[0.8, 0.1, 0.1], [0.7, 0.2, 0.1], [0.1, 0.9, 0.0], [0.6, 0.3, 0.1]])
    # Query 0 is split: Gaussians 1 and 3 form its second piece (column 3).
    split = QuerySplit(owner=torch.tensor([-1, 3, -1, 3]), source=torch.tensor([0, 0, 1, 0]),
                       parent=torch.tensor([0, 1, 2, 0]))
    head = SplitInstanceHead(_Inner(), split)
    out = head.gaussian_channels({"labels": labels}, None, torch.tensor([3, 2, 1]))
    expect = torch.tensor([[0.0, 0.3, 0.1, 0.6], [0.1, 0.9, 0.0, 0.0], [0.0, 0.2, 0.1, 0.7]])
    assert torch.equal(out, expect) and head.num_queries == 4
    every = head.gaussian_instance_labels(None, labels)
    assert torch.allclose(every.sum(1), labels.sum(1)) and every.argmax(1).tolist() == [0, 3, 1, 3]


def test_tiny_run_with_grouping_restores_the_head_and_rescores_the_same(tmp_path):
    from psplat.eval.config import EvalConfig
    from psplat.predict.pipeline import render_frames
    from psplat.tools.robustness import rescore
    from psplat.tools.run_folder import load_run

    run, metrics = train_tiny_run(tmp_path, "eval.gaussian_grouping=0.85", "eval.min_segment_frac=0")
    assert rescore(run, {})["test/pq"] == pytest.approx(metrics["test/pq"], abs=1e-6)
    loaded = load_run(run)
    head = loaded.module.heads["instance"]
    frames = render_frames(loaded.module, loaded.scene, EvalConfig(gaussian_grouping=0.85, min_segment_frac=0.0))
    assert loaded.module.heads["instance"] is head  # the split head was only worn for the renders
    assert all(f["panoptic_instance"].max() <= 2 * head.num_queries for f in frames)


def test_segment_edges_marks_pixels_with_another_segment_within_the_radius():
    sem = torch.full((7, 8), 1, dtype=torch.long)  # wall
    ins = torch.zeros(7, 8, dtype=torch.long)
    sem[2:5, 3:7] = 5  # rows 2-4, columns 3-5: a chair (id 1) ...
    ins[2:5, 3:6] = 1
    ins[2:5, 6] = 2  # ... and column 6: a second chair of the same class (id 2)
    edges = segment_edges(sem, ins, radius=1)
    # Hand-worked with 3 x 3 boxes: every wall pixel touching a chair (rows 1-5, columns 2-7) and
    # every chair pixel but (3, 4), the only one whose box holds the first chair alone.
    want = torch.zeros(7, 8, dtype=torch.bool)
    want[1:6, 2:8] = True
    want[3, 4] = False
    assert torch.equal(edges, want)
    assert not segment_edges(sem, ins, radius=0).any()  # a 1 x 1 box never sees another segment
    assert segment_edges(sem, ins, radius=2)[0].any()  # row 0 reaches the chairs at radius 2
