"""Merged thing segments split by the other views (psplat/mask_repair/segment_split.py): hand-worked
helpers, the views' ids against a brute force, planted merges, and the config key end to end."""


import numpy as np
import pytest
import torch

from psplat.mask_repair.segment_split import (
    cluster_by_apart_views,
    join_unconfirmed,
    neighbour_ids,
    sample_pixels,
    split_labels,
    split_merged_segments,
    views_holding_apart,
)
from tests.data.repair_defaults import split_kwargs
from tests.data.test_mask_view_vote import _plane_views, _scene
from tests.data.vote_reference import foreign_ids

WALL, CHAIR = 1, 3


def test_sample_pixels_prefers_the_interior_and_repeats():
    mask = torch.zeros(12, 12, dtype=torch.bool)
    mask[1:11, 1:11] = True  # 100 pixels
    interior = torch.zeros_like(mask)
    interior[3:9, 3:9] = True  # 36 of them
    got = sample_pixels(mask, interior, 20, seed=7)
    assert got.numel() == 20 and interior.reshape(-1)[got].all() and got.unique().numel() == 20
    assert torch.equal(got, sample_pixels(mask, interior, 20, seed=7))
    assert not torch.equal(got, sample_pixels(mask, interior, 20, seed=8))
    wide = sample_pixels(mask, interior, 50, seed=7)  # the interior has too few: the whole mask
    assert wide.numel() == 50 and mask.reshape(-1)[wide].all() and not interior.reshape(-1)[wide].all()
    assert torch.equal(sample_pixels(mask, interior, 500, seed=7), mask.reshape(-1).nonzero().flatten())


def test_split_labels_hand_worked():
    mask = torch.tensor([[False, True, True, True, True, True, True, False]])
    # samples at columns 1 and 6 (flat indices), clusters 0 and 1
    got = split_labels(mask, torch.tensor([1, 6]), torch.tensor([0, 1]))
    assert got.tolist() == [[-1, 0, 0, 0, 1, 1, 1, -1]]  # col 3: 2 from col 1, 3 from col 6
    mask2 = torch.zeros(3, 3, dtype=torch.bool)
    mask2[:, 0] = mask2[2, :] = True
    got = split_labels(mask2, torch.tensor([0, 8]), torch.tensor([1, 0]))  # samples (0,0) and (2,2)
    assert got[0, 0] == 1 and got[1, 0] == 1  # (1,0): 1 from (0,0), sqrt(5) from (2,2)
    assert got[2, 1] == 0 and got[2, 2] == 0 and got[2, 0] in (0, 1)  # (2,0): a tie
    assert (got[~mask2] == -1).all()


@pytest.mark.parametrize("tol", [0.03, 0.3])
def test_neighbour_ids_match_brute_force(tol):
    labels, depths, K, c2w = _plane_views(n=4, seed=5)
    rng = np.random.default_rng(2)
    instance = torch.from_numpy(rng.integers(0, 4, size=labels.shape))
    edges = torch.from_numpy(rng.random(labels.shape) < 0.2)
    from psplat.core.geometry import camera_to_world, depth_to_camera_points

    pts = camera_to_world(depth_to_camera_points(depths[0], K[0]), c2w[0]).reshape(-1, 3)[depths[0].reshape(-1) > 0]
    cls = torch.from_numpy(rng.integers(1, 4, size=pts.shape[0]))
    got = neighbour_ids(pts, cls, labels, instance, edges, depths, K, c2w, [1, 2, 3], tol)
    want = foreign_ids(pts.double().numpy(), cls.numpy(), labels.numpy(), instance.numpy(), edges.numpy(),
                       depths.double().numpy(), K.double().numpy(), c2w.double().numpy(), [1, 2, 3], tol)
    assert np.array_equal(got.numpy(), want)
    assert (want >= 0).sum() > 20  # not a vacuous comparison


def _two_chairs(frames, h=24, w=32):
    """Cameras at one pose facing a wall 2 m away; chairs A (rows 4-19, cols 2-17) and B (cols
    18-29) touch.  Every frame gives A and B their own ids (different numbers in each frame)."""
    K = torch.tensor([[16.0, 0, w / 2], [0, 16.0, h / 2], [0, 0, 1]]).repeat(frames, 1, 1)
    c2w = torch.eye(4).repeat(frames, 1, 1)
    depth = np.full((frames, h, w), 2.0, np.float32)
    sem = np.full((frames, h, w), WALL, np.uint8)
    ins = np.zeros((frames, h, w), np.uint8)
    sem[:, 4:20, 2:30] = CHAIR
    for f in range(frames):
        ins[f, 4:20, 2:18] = 1 + f % 3
        ins[f, 4:20, 18:30] = 4 + f % 2
    return sem, ins, depth, K, c2w


def test_a_planted_merge_is_split_along_the_true_boundary():
    sem, ins, depth, K, c2w = _two_chairs(frames=6)
    ins[0, 4:20, 2:30] = 7  # frame 0: A and B merged into one segment
    ins[5, 4:20, 2:30] = 2  # frame 5 (a test frame): merged too, never touched
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2, 3, 4])
    got = split_merged_segments(scene, **split_kwargs(views=4, depth_tol=0.03))
    new_ins = scene.pseudo_instance.numpy()
    assert got["segments"] == 1 and got["pieces"] == 1
    assert got["pixels"] == pytest.approx(16 * 12 / (5 * 24 * 32))
    assert (new_ins[0, 4:20, 2:18] == 7).all()  # A, the larger part, keeps the id
    assert (new_ins[0, 4:20, 18:30] == 8).all()  # B: a fresh id (the frame's largest + 1)
    assert np.array_equal(new_ins[1:], ins[1:])  # separate objects stay as they are; test frame too
    assert np.array_equal(scene.pseudo_semantic.numpy(), sem)  # classes never change
    assert np.array_equal(scene.pseudo_instance_as_read.numpy(), ins)


def test_the_share_rule_a_pair_the_views_put_together_more_than_the_threshold_stays_one():
    """min_apart_views=None: the co-membership share alone decides."""
    sem, ins, depth, K, c2w = _two_chairs(frames=13)
    ins[:12, 4:20, 2:30] = 3  # merged in frame 0 and in 11 of its 12 views; frame 12 separates
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=list(range(13)))
    got = split_merged_segments(scene, **split_kwargs(views=12, depth_tol=0.03, threshold=0.9, min_apart_views=None))
    assert got["segments"] == 0 and np.array_equal(scene.pseudo_instance.numpy(), ins)  # 11/12 > 0.9
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=list(range(13)))
    got = split_merged_segments(scene, **split_kwargs(views=12, depth_tol=0.03, threshold=0.95, min_apart_views=None))
    assert got["segments"] == 12  # 11/12 <= 0.95: every merged frame split (frame 12 is apart already)


@pytest.mark.parametrize("apart_frames, min_views, split", [(1, 2, False), (2, 2, True), (2, 3, False), (1, 1, True)])
def test_a_pair_is_split_when_enough_views_hold_it_apart(apart_frames, min_views, split):
    """The default rule: parts held apart by at least min_apart_views views, however many merge them."""
    frames = 14
    sem, ins, depth, K, c2w = _two_chairs(frames=frames)
    ins[:frames - apart_frames, 4:20, 2:30] = 3  # the last `apart_frames` frames separate the chairs
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=list(range(frames)))
    got = split_merged_segments(scene, **split_kwargs(views=frames - 1, depth_tol=0.03, min_apart_views=min_views))
    new_ins = scene.pseudo_instance.numpy()
    if not split:
        assert got["segments"] == 0 and np.array_equal(new_ins, ins)
        return
    assert got["segments"] == frames - apart_frames  # every merged frame
    for f in range(frames - apart_frames):  # split along the true boundary: A keeps the id, B is new
        a, b = new_ins[f, 4:20, 2:18], new_ins[f, 4:20, 18:30]
        assert set(np.unique(a)) <= {3, 4} and set(np.unique(b)) <= {3, 4}
        # The separating views see a rim at the line, so no sample there is placed; the pixels
        # follow the nearest placed sample and may miss the line by a pixel or two, never more.
        assert (a[:, :-2] == 3).all() and (b[:, 2:] == 4).all()
        assert (a == 3).mean() > 0.97 and (b == 4).mean() > 0.97


def test_views_holding_apart_hand_worked():
    part = torch.tensor([0, 0, 0, 1, 1, 1])
    obs = torch.tensor([[1, 1, 1, 5],   # columns are views
                        [1, 1, 2, 5],
                        [1, -1, 3, -1],
                        [2, 1, 4, -1],
                        [2, 1, 4, -1],
                        [2, 1, 4, 6]])
    # view 0: ids 1 | 2 -> apart; view 1: 1 | 1 -> together; view 2: part 0 reads 1, 2, 3 (no id
    # has 0.6 of its reads) -> no say; view 3: part 1 has one read (< 2) -> no say
    got = views_holding_apart(obs, part, 2, strong=0.6, min_read=2)
    assert got.tolist() == [[0, 1], [1, 0]]
    assert views_holding_apart(obs, part, 2, strong=0.3, min_read=2).tolist() == [[0, 2], [2, 0]]  # view 2 counts


def _three_parts_obs(rng, apart_ab, apart_ac, apart_bc, views=20, per=30, hole=0.2):
    """[3 per, views] ids: parts A, B, C read with one id, except in the views that separate a pair
    (the third part unseen there)."""
    obs = torch.full((3 * per, views), 9, dtype=torch.long)
    v = 0
    for (p, q), k in zip([(0, 1), (0, 2), (1, 2)], (apart_ab, apart_ac, apart_bc)):
        r = 3 - p - q
        for _ in range(k):
            obs[q * per:(q + 1) * per, v] = 1 + q  # part q takes its own id in view v ...
            obs[r * per:(r + 1) * per, v] = -1  # ... and the third part is out of view
            v += 1
    obs[torch.from_numpy(rng.random(obs.shape) < hole)] = -1
    return obs


def test_join_unconfirmed_joins_the_pairs_too_few_views_hold_apart():
    rng = np.random.default_rng(0)
    part = torch.arange(3).repeat_interleave(30)
    obs = _three_parts_obs(rng, 2, 2, 0, hole=0.0)  # B and C are never held apart
    got = join_unconfirmed(obs, part, 2)
    assert got.tolist() == [1] * 30 + [0] * 60  # B+C, the larger part, first
    # B+C as a whole is held apart from A by 2 + 2 views: kept at 3 and 4, one object at 5
    assert join_unconfirmed(obs, part, 4).tolist() == [1] * 30 + [0] * 60
    assert join_unconfirmed(obs, part, 5) is None
    obs1 = _three_parts_obs(rng, 1, 1, 1, hole=0.0)
    assert torch.equal(join_unconfirmed(obs1, part, 1), part)  # each pair held apart once, kept at 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cluster_by_apart_views_finds_a_planted_partition(seed):
    """Parts A, B, C planted with sample order shuffled: A and B held apart by 2 views, C by 3 from
    each; 20 % of the reads missing."""
    rng = np.random.default_rng(seed)
    truth = torch.arange(3).repeat_interleave(30)
    obs = _three_parts_obs(rng, 2, 3, 3)
    perm = torch.from_numpy(rng.permutation(90))
    got = cluster_by_apart_views(obs[perm], 2)
    assert got is not None
    t = truth[perm]

    def same_partition(got, want):  # the placed samples carry the planted parts, up to names
        placed = got >= 0
        assert placed.float().mean() > 0.9
        pairs = {(int(a), int(b)) for a, b in zip(got[placed], want[placed])}
        return len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})

    assert same_partition(got, t) and got.max() == 2
    got3 = cluster_by_apart_views(obs[perm], 3)  # A and B are one object at 3 views, C apart
    assert same_partition(got3, torch.where(t == 2, 1, 0)) and got3.max() == 1
    assert (got3[(t < 2) & (got3 >= 0)] == 0).all()  # A+B, the larger, first
    assert cluster_by_apart_views(obs[perm], 7) is None  # C is held apart by 3 + 3 views
    assert cluster_by_apart_views(obs[:30], 1) is None  # under 2 x min_size samples


def test_no_fresh_id_beyond_the_id_storage():
    sem, ins, depth, K, c2w = _two_chairs(frames=5)
    ins[0, 4:20, 2:30] = 255  # uint8: no id above 255 is left for B
    scene = _scene(sem.copy(), ins.copy(), depth, K, c2w, train_ids=[0, 1, 2, 3, 4])
    assert split_merged_segments(scene, **split_kwargs(views=4))["segments"] == 0
    assert np.array_equal(scene.pseudo_instance.numpy(), ins)


def test_bad_settings_name_their_key():
    sem, ins, depth, K, c2w = _two_chairs(frames=3)
    scene = _scene(sem, ins, depth, K, c2w, train_ids=[0, 1, 2])
    for kwargs, key in [({"views": 0}, "mask_repair.segment_split"), ({"depth_tol": 1.5}, "mask_repair.vote_depth_tol"),
                        ({"threshold": 1.0}, "mask_repair.segment_split_threshold"),
                        ({"min_apart_views": 0}, "mask_repair.segment_split_min_apart_views"),
                        ({"min_apart_views": 1.5}, "mask_repair.segment_split_min_apart_views")]:
        with pytest.raises(ValueError, match=key):
            split_merged_segments(scene, **split_kwargs(**{"views": 2, **kwargs}))


def test_the_config_key_reaches_the_scene_and_merged_objects_come_apart(tmp_path):
    """mask_repair.segment_split through load_scene_from_config on an embedded scene at twice the
    default noise: training ids change (classes and test frames do not), and fewer pairs of
    ground-truth objects share a pseudo segment."""
    from psplat.train.job import load_scene_from_config
    from tests.data.embedded import noisy_embedded_data_config

    cfg = noisy_embedded_data_config(tmp_path, 160, 120, 48, "mask_repair.segment_split=16")
    scene = load_scene_from_config(cfg)
    ids = list(scene.train_ids)
    gs, gi = scene.load_ground_truth(ids, (scene.width, scene.height))
    cfg.mask_repair.segment_split = None
    plain = load_scene_from_config(cfg)

    def merged_pairs(stack):
        """(pairs of same-class GT objects that share a pseudo segment, pairs seen) over the frames."""
        together = seen = 0
        for k, i in enumerate(ids):
            g, gin = np.asarray(gs[k]), np.asarray(gi[k])
            ps, pi = scene.pseudo_semantic[i].numpy(), stack[i].numpy()
            main = {}
            for c in scene.classes.thing_ids:
                for a in np.unique(gin[(g == c) & (gin > 0)]):
                    sel = (g == c) & (gin == a) & (ps == c) & (pi > 0)
                    if sel.sum() >= 15:
                        main[(c, a)] = np.bincount(pi[sel]).argmax()
            keys = sorted(main)
            for x, kx in enumerate(keys):
                for ky in keys[x + 1:]:
                    if kx[0] == ky[0]:
                        seen += 1
                        together += main[kx] == main[ky]
        return together, seen

    assert not np.array_equal(scene.pseudo_instance[ids].numpy(), plain.pseudo_instance[ids].numpy())
    (t_split, n), (t_plain, n2) = merged_pairs(scene.pseudo_instance), merged_pairs(plain.pseudo_instance)
    assert n == n2 and t_split < t_plain
    assert np.array_equal(scene.pseudo_semantic.numpy(), plain.pseudo_semantic.numpy())
    test = list(scene.test_ids)
    assert np.array_equal(scene.pseudo_instance[test].numpy(), plain.pseudo_instance[test].numpy())
