"""eval.merge_split_queries: same-class queries that the training pseudo masks keep in one
segment are one object split over two queries (psplat/predict/fusion.py)."""

import json

import pytest
import torch

from psplat.eval.config import EvalConfig
from psplat.predict.fusion import merge_split_queries, pseudo_mask_co_ownership
from tests.eval.tiny_run import train_tiny_run

THINGS = torch.tensor([5, 6])


def _frame(q_left, q_right, seg_left, seg_right, w=20):
    """A 10 x w frame: left half owned by query q_left, right half by q_right; pseudo instance
    ids seg_left / seg_right on the halves (class 5, a thing); one stuff column (class 1)."""
    q = torch.zeros(10, w, dtype=torch.long)
    q[:, : w // 2], q[:, w // 2:] = q_left, q_right
    sem = torch.full((10, w), 5)
    ins = torch.zeros(10, w, dtype=torch.long)
    ins[:, : w // 2], ins[:, w // 2:] = seg_left, seg_right
    sem[:, -1], ins[:, -1] = 1, 0  # stuff: never counted
    return q, sem, ins


def test_co_ownership_counts_planted_frames():
    # Queries 0 and 1 cover the two halves of one pseudo segment in 3 frames (a split object);
    # queries 0 and 2 cover two different segments in 2 frames (two objects side by side).
    frames = [_frame(0, 1, 7, 7) for _ in range(3)] + [_frame(0, 2, 3, 4) for _ in range(2)]
    q, s, i = zip(*frames)
    together, apart = pseudo_mask_co_ownership(list(q), list(s), list(i), THINGS, num_queries=4)
    assert together[0, 1] == 3 and together[1, 0] == 3 and apart[0, 1] == 0
    assert apart[0, 2] == 2 and together[0, 2] == 0
    assert together[3].sum() == 0 and apart[3].sum() == 0  # query 3 owns nothing
    assert torch.all(together.diagonal() == 0) and torch.all(apart.diagonal() == 0)


def test_co_ownership_needs_a_majority_and_min_pixels():
    # Query 1 owns 10 px of segment 7 and 90 px of segment 8: it belongs to 8 (its majority).
    q = torch.zeros(10, 20, dtype=torch.long)
    q[:, 10:] = 1
    q[0, :10] = 1  # 10 of query 1's pixels spill into the left segment
    sem = torch.full((10, 20), 5)
    ins = torch.full((10, 20), 7)
    ins[:, 10:] = 8
    together, apart = pseudo_mask_co_ownership([q], [sem], [ins], THINGS, num_queries=2)
    assert apart[0, 1] == 1 and together[0, 1] == 0
    # Raise min_px above query 1's pixel count: it belongs nowhere, so no pair is counted.
    together, apart = pseudo_mask_co_ownership([q], [sem], [ins], THINGS, num_queries=2, min_px=200)
    assert together.sum() == 0 and apart.sum() == 0


def test_merge_split_queries_merges_split_not_touching_nor_other_class():
    q_class = torch.tensor([5, 5, 5, 6, 5, 5])
    together = torch.zeros(6, 6)
    apart = torch.zeros(6, 6)

    def put(m, a, b, v):
        m[a, b] = m[b, a] = v

    put(together, 0, 1, 9)  # split: 9 of 10 frames in one segment
    put(apart, 0, 1, 1)
    put(together, 1, 2, 3)  # touching objects, merged by the masks in 30% of the frames
    put(apart, 1, 2, 7)
    put(together, 0, 3, 10)  # one segment always, but another class: kept apart
    put(together, 4, 5, 2)  # one segment, but seen together in only 2 frames (< min_frames)
    to = merge_split_queries(together, apart, q_class, threshold=0.7)
    assert to.tolist() == [0, 0, 2, 3, 4, 5]
    # Transitive: 2 joins 1 (hence 0) once the threshold is below its share (0.3).
    assert merge_split_queries(together, apart, q_class, threshold=0.2).tolist() == [0, 0, 0, 3, 4, 5]
    assert merge_split_queries(together, apart, q_class, threshold=0.7, min_frames=2).tolist() == [0, 0, 2, 3, 4, 4]


def test_eval_config_checks_the_threshold():
    assert EvalConfig.from_mapping({"merge_split_queries": 0.7, "gaussian_grouping": None}).merge_split_queries == 0.7
    with pytest.raises(ValueError, match="applies only with eval.gaussian_grouping=null"):
        EvalConfig(merge_split_queries=0.7, gaussian_grouping=0.92)  # the grouping replaces it: never both
    with pytest.raises(ValueError, match="eval.merge_split_queries"):
        EvalConfig(merge_split_queries=1.5)
    with pytest.raises(ValueError, match="eval.mixed_query_share"):
        EvalConfig(mixed_query_share=0.0)


def test_tiny_run_with_merging_and_rescore_round_trip(tmp_path):
    """A tiny run evaluated with the merge on; `psplat.tools.robustness.rescore` of the saved run with
    the same options gives the run's own PQ (same pipeline), and threshold 0 merges at least as
    much (never more segments)."""
    from psplat.tools.robustness import rescore

    run, _ = train_tiny_run(tmp_path, "eval.merge_split_queries=0.7", "eval.min_segment_frac=0",
                            "eval.gaussian_grouping=null")
    saved = json.loads((run / "metrics.json").read_text())
    assert rescore(run, {})["test/pq"] == pytest.approx(saved["test/pq"], abs=1e-6)

    from psplat.predict.pipeline import render_frames
    from psplat.tools.run_folder import load_run

    loaded = load_run(run)

    def segments(threshold):
        ecfg = EvalConfig(merge_split_queries=threshold, min_segment_frac=0.0, gaussian_grouping=None)
        frames = render_frames(loaded.module, loaded.scene, ecfg)
        ins = torch.stack([f["panoptic_instance"] for f in frames])
        return {int(v) for v in ins.unique()} - {0}

    off, strict, all_ = segments(None), segments(0.7), segments(0.0)
    # Merging only relabels a query's pixels with its group's lowest query: ids are a subset.
    assert strict <= off and all_ <= strict | off and len(all_) <= len(strict) <= len(off)


def test_mixed_queries_keep_per_pixel_classes():
    from psplat.predict.fusion import mixed_queries, query_class_fusion, query_class_histogram

    # 2 x 6 frame: query 0 covers a chair (class 5, 3 px) and a cabinet (class 6, 3 px);
    # query 1 covers a clean chair; class 1 is stuff.
    q = torch.tensor([[0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 0, 0]])
    sem = torch.tensor([[5, 5, 5, 6, 6, 6], [5, 5, 5, 5, 1, 1]])
    hist = query_class_histogram([q], [sem], THINGS, num_queries=2, num_classes=7)
    assert hist[0, 5] == 3 and hist[0, 6] == 3 and hist[1, 5] == 4 and hist[:, 1].sum() == 0  # stuff not counted
    mixed = mixed_queries(hist, 0.25)
    assert mixed.tolist() == [True, False]
    assert mixed_queries(hist, 0.5).tolist() == [True, False]  # 3 of 6 is exactly half
    probs = torch.nn.functional.one_hot(q, 2).float()
    q_class = torch.tensor([5, 5])  # the 3D vote called query 0 a chair
    s_vote, i_vote = query_class_fusion(sem, probs, q_class, THINGS)
    assert (s_vote[0] == 5).all()  # the cabinet is relabelled chair without the rule
    s_mix, i_mix = query_class_fusion(sem, probs, q_class, THINGS, mixed)
    assert s_mix.tolist() == sem.tolist()  # per-pixel classes kept for query 0 (and query 1 agrees)
    assert i_mix.tolist() == i_vote.tolist() == [[1] * 6, [2, 2, 2, 2, 0, 0]]
    s_other, _ = query_class_fusion(sem, probs, torch.tensor([6, 6]), THINGS, mixed)
    assert s_other[1, :4].tolist() == [6] * 4  # an unmixed query still takes its voted class
