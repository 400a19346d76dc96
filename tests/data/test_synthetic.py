"""Synthetic scene generator: determinism, content, and multi-view geometric consistency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from psplat.core.geometry import backproject_frames, depth_to_normals
from psplat.data.scene_reader import load_ground_truth, load_scene
from psplat.data.synthetic import (
    CLASSES,
    SyntheticSceneConfig,
    build_layout,
    ensure_synthetic_scene,
    generate_scene,
    main,
    write_synthetic_scene,
)

TINY = dict(width=40, height=30, num_frames=10)
# Exact depth and frames ~11 deg apart along the path, for the geometric checks.
EXACT = dict(TINY, loops=0.3, depth_noise=0.0, depth_edge_dropout=0.0)


@pytest.fixture(scope="module")
def exact_scene(tmp_path_factory):
    """(in-memory scene, loaded SceneData) of the exact-depth tiny scene, read back via the reader."""
    scene = generate_scene(SyntheticSceneConfig(**EXACT))
    root = write_synthetic_scene(scene, tmp_path_factory.mktemp("exact"))
    return scene, load_scene(root), root


def _files(root) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_files_other_seed_differs(tmp_path):
    a = _files(write_synthetic_scene(generate_scene(SyntheticSceneConfig(**TINY)), tmp_path / "a"))
    b = _files(write_synthetic_scene(generate_scene(SyntheticSceneConfig(**TINY)), tmp_path / "b"))
    assert a == b
    c = _files(write_synthetic_scene(generate_scene(SyntheticSceneConfig(**TINY, seed=1)), tmp_path / "c"))
    assert a.keys() == c.keys()
    for folder in ("color", "depth", "pose", "pseudo_instance"):
        assert any(a[k] != c[k] for k in a if k.startswith(folder + "/")), folder


def test_class_and_instance_counts():
    assert len(CLASSES.stuff_ids) >= 3 and len(CLASSES.thing_ids) >= 5
    things = [o for o in build_layout(0).objects if o.instance_id > 0]
    assert len(things) >= 12
    assert sorted({o.instance_id for o in things}) == list(range(1, len(things) + 1))
    per_class = np.bincount([o.class_id for o in things], minlength=CLASSES.num_classes)
    assert (per_class >= 3).sum() >= 2  # e.g. 4 chairs and 3 boxes
    assert all(CLASSES.is_thing(o.class_id) for o in things)


def test_frames_show_the_room(exact_scene):
    scene, data, _ = exact_scene
    assert len(set(np.unique(scene.gt_instance)) - {0}) >= 12  # nearly every instance is seen
    assert set(CLASSES.stuff_ids) <= set(np.unique(scene.gt_semantic).tolist())
    assert (scene.depths > 0).all()  # closed room: every ray hits something
    # Stuff carries instance 0, things a positive id.
    thing = np.isin(scene.gt_semantic, CLASSES.thing_ids)
    assert (scene.gt_instance[~thing] == 0).all() and (scene.gt_instance[thing] > 0).all()
    assert data.num_frames == 10 and data.test_ids == [2, 7]
    # Textured, not flat: a wall region varies in colour.
    wall = scene.gt_semantic == CLASSES.names.index("wall")
    assert scene.images[wall].std(0).mean() > 5


def _reproject(data, a: int, b: int):
    """Points of frame a's pixels seen in frame b.

    -> (valid [N] bool: a smooth, visible-region sample, diff [N] = depth_b(interp) - z_in_b,
        (rows, cols) of the pixels in a, (rows, cols) of the nearest pixels in b).
    """
    H, W, K = data.height, data.width, data.K[0].double()
    depth_a, depth_b = data.depths[a].double(), data.depths[b].double()
    pts, _ = backproject_frames(data, [a])  # all pixels valid in an exact scene: row-major order
    assert pts.shape[0] == H * W
    w2c = torch.linalg.inv(data.c2w[b].double())
    cam = pts.double() @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[:, 2]
    # Continuous pixel coords with centres at +0.5 -> index space of the centres.
    u = K[0, 0] * cam[:, 0] / z + K[0, 2] - 0.5
    v = K[1, 1] * cam[:, 1] / z + K[1, 2] - 0.5
    c0, r0 = u.floor().long(), v.floor().long()
    inside = (z > 0.1) & (c0 >= 0) & (c0 < W - 1) & (r0 >= 0) & (r0 < H - 1)
    c0, r0 = c0.clamp(0, W - 2), r0.clamp(0, H - 2)
    n4 = torch.stack([depth_b[r0, c0], depth_b[r0, c0 + 1], depth_b[r0 + 1, c0], depth_b[r0 + 1, c0 + 1]])
    fu, fv = u - c0, v - r0
    # Inverse depth is affine in pixel coordinates on a plane: interpolate it, not depth.
    inv = (1 / n4[0] * (1 - fu) * (1 - fv) + 1 / n4[1] * fu * (1 - fv)
           + 1 / n4[2] * (1 - fu) * fv + 1 / n4[3] * fu * fv)
    smooth_b = (n4.max(0).values - n4.min(0).values) < 0.05 * n4.min(0).values
    pad = torch.nn.functional.pad(depth_a[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    around = torch.stack([pad[1:-1, 2:], pad[1:-1, :-2], pad[2:, 1:-1], pad[:-2, 1:-1]])
    smooth_a = ((around - depth_a).abs().max(0).values < 0.05 * depth_a).reshape(-1)
    rows_a, cols_a = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    near_b = ((v + 0.5).floor().long().clamp(0, H - 1), (u + 0.5).floor().long().clamp(0, W - 1))
    return inside & smooth_a & smooth_b, 1 / inv - z, (rows_a.reshape(-1), cols_a.reshape(-1)), near_b


@pytest.fixture(scope="module")
def frame_pairs(exact_scene):
    """Reprojections for all pairs one and two frames apart (both directions of the path)."""
    _, data, _ = exact_scene
    pairs = [(a, a + k) for k in (1, 2) for a in range(data.num_frames - k)] + [(9, 8), (5, 3)]
    return [(a, b, *_reproject(data, a, b)) for a, b in pairs]


def test_depth_reprojects_between_frames(frame_pairs):
    """Frame a's depth, lifted to world and projected into b, matches b's depth where visible:
    checks depth is camera z (not ray length), c2w direction, K and the +0.5 pixel centres."""
    diff = torch.cat([d[v] for _, _, v, d, _, _ in frame_pairs])
    assert diff.numel() > 1000
    assert diff.abs().median() < 1e-3
    assert (diff.abs() < 5e-3).float().mean() > 0.7  # the rest is occluded in b (diff < 0)
    assert (diff > 1e-2).float().mean() < 0.03  # b never sees through a surface a saw
    for a, b, valid, d, _, _ in frame_pairs:  # and no single pair is off (a broken pose)
        if valid.sum() > 50:
            assert d[valid].abs().median() < 2e-3, (a, b)


def test_gt_instances_consistent_across_frames(exact_scene, frame_pairs):
    """A world point keeps its GT instance (and class) id in every frame that sees it."""
    _, data, root = exact_scene
    sem, inst = load_ground_truth(root, data.frame_names)
    same_inst, same_sem = [], []
    for a, b, valid, diff, (ra, ca), (rb, cb) in frame_pairs:
        seen = valid & (diff.abs() < 5e-3)
        thing = seen & (inst[a][ra, ca] > 0)
        same_inst.append(inst[a][ra, ca][thing] == inst[b][rb, cb][thing])
        same_sem.append(sem[a][ra, ca][seen] == sem[b][rb, cb][seen])
    same_inst, same_sem = torch.cat(same_inst), torch.cat(same_sem)
    assert same_inst.numel() > 200
    assert same_inst.float().mean() > 0.97 and same_sem.float().mean() > 0.97


def test_floor_normals_point_up(exact_scene):
    scene, data, _ = exact_scene
    floor = CLASSES.names.index("floor")
    up = []
    for i in range(data.num_frames):
        n_cam = depth_to_normals(data.depths[i], data.K[i])
        assert torch.allclose(n_cam.norm(dim=-1)[n_cam.norm(dim=-1) > 0], torch.tensor(1.0))
        n_world = n_cam @ data.c2w[i, :3, :3].T
        mask = torch.from_numpy(scene.gt_semantic[i] == floor) & (n_cam.norm(dim=-1) > 0)
        up.append(n_world[mask][:, 2])
    up = torch.cat(up)
    assert up.numel() > 100
    # Pixels next to walls / the rug's edge mix two surfaces; the rest is flat floor.
    assert up.median() > 0.999 and (up > 0.95).float().mean() > 0.85


def test_pseudo_masks_are_unassociated_and_noisy(exact_scene):
    scene, _, _ = exact_scene
    agree = (scene.pseudo_semantic == scene.gt_semantic).mean()
    assert 0.6 < agree < 0.99  # noisy, but mostly right
    maps = []
    for i in range(len(scene.c2w)):
        gt, ps = scene.gt_instance[i], scene.pseudo_instance[i]
        maps.append({g: np.bincount(ps[gt == g]).argmax() for g in (1, 2, 3, 4, 5) if (gt == g).sum() > 20})
    assert len({tuple(sorted(m.items())) for m in maps if len(m) >= 2}) > 1


def test_default_sensor_noise_is_realistic(tmp_path):
    scene = generate_scene(SyntheticSceneConfig(**TINY))
    clean = generate_scene(SyntheticSceneConfig(**TINY, depth_noise=0.0, depth_edge_dropout=0.0))
    holes = scene.depths == 0
    assert 0 < holes.mean() < 0.1
    err = np.abs(scene.depths - clean.depths)[~holes]
    assert 0 < np.median(err) < 0.02
    np.testing.assert_array_equal(scene.images, clean.images)  # noise is in depth only


def test_ensure_synthetic_scene_caches(tmp_path):
    root = ensure_synthetic_scene(tmp_path, **TINY)
    stamp = (root / "depth" / "0.png").stat().st_mtime_ns
    assert ensure_synthetic_scene(tmp_path, **TINY) == root
    assert (root / "depth" / "0.png").stat().st_mtime_ns == stamp  # not regenerated
    assert ensure_synthetic_scene(tmp_path, **TINY, seed=3) != root
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]  # temp dirs cleaned
    data = load_scene(root)
    assert data.images.shape == (10, 30, 40, 3) and data.classes == CLASSES
    assert ensure_synthetic_scene(tmp_path, **TINY, noise={"merge_rate": 0.0}) != root
    with pytest.raises(TypeError, match="unknown synthetic scene option"):
        ensure_synthetic_scene(tmp_path, widht=10)


def test_cli_writes_scene_and_preview(tmp_path, capsys):
    main(["--out", str(tmp_path / "s"), "--width", "40", "--height", "30", "--frames", "10"])
    out = capsys.readouterr().out
    assert "frames: 10" in out and "instances: 14" in out
    assert (tmp_path / "s" / "preview.png").is_file() and (tmp_path / "s" / "splits.json").is_file()


# ---------------------------------------------------------------- options off the tuned case

def test_noise_scale_scales_the_chosen_kind_only():
    base = SyntheticSceneConfig(**TINY)
    double = SyntheticSceneConfig(**TINY, noise_scale=2.0)
    n = base.noise
    assert double.mask_noise == dataclasses.replace(
        n, boundary_jitter_px=2 * n.boundary_jitter_px, thing_flip_rate=2 * n.thing_flip_rate,
        stuff_flip_rate=2 * n.stuff_flip_rate, thing_miss_rate=2 * n.thing_miss_rate,
        stuff_miss_rate=2 * n.stuff_miss_rate, merge_rate=2 * n.merge_rate)
    assert double.sensor_depth_noise == 2 * base.depth_noise
    merge = SyntheticSceneConfig(**TINY, noise_scale=3.0, noise_kind="merge")
    assert merge.mask_noise == dataclasses.replace(n, merge_rate=min(3 * n.merge_rate, 1.0))
    assert merge.sensor_depth_noise == base.depth_noise
    depth = SyntheticSceneConfig(**TINY, noise_scale=3.0, noise_kind="depth")
    assert depth.mask_noise == n and depth.sensor_depth_noise == 3 * base.depth_noise
    off = SyntheticSceneConfig(**TINY, noise_scale=0.0).mask_noise
    assert off.merge_rate == off.thing_flip_rate == off.boundary_jitter_px == 0.0
    with pytest.raises(ValueError, match="noise_kind"):
        SyntheticSceneConfig(**TINY, noise_kind="blur")


def test_zero_noise_masks_equal_ground_truth_up_to_ids():
    scene = generate_scene(SyntheticSceneConfig(**TINY, noise_scale=0.0))
    np.testing.assert_array_equal(scene.pseudo_semantic, scene.gt_semantic)
    # Ids are still permuted per frame, but each GT instance maps to exactly one pseudo id.
    for f in range(len(scene.c2w)):
        pairs = set(zip(scene.gt_instance[f].ravel().tolist(), scene.pseudo_instance[f].ravel().tolist()))
        assert len({g for g, _ in pairs}) == len(pairs)


def test_new_options_keep_the_default_scene_and_its_cache_key():
    default = SyntheticSceneConfig(**TINY)
    explicit = SyntheticSceneConfig(**TINY, noise_scale=1.0, noise_kind="all", specular=0.0,
                                    exposure_std=0.0, depth_hole_rate=0.0, depth_max_m=0.0)
    assert default.digest() == explicit.digest()
    assert SyntheticSceneConfig(**TINY, specular=0.5).digest() != default.digest()


def test_specular_is_view_dependent_and_exposure_spares_held_out_frames():
    from psplat.data.synthetic.generate import exposure_gains

    plain = generate_scene(SyntheticSceneConfig(**TINY))
    shiny = generate_scene(SyntheticSceneConfig(**TINY, specular=1.0))
    diff = shiny.images.astype(int) - plain.images.astype(int)
    assert (diff >= 0).all() and (diff > 0).any()  # highlights only add light
    # A highlight moves with the camera: the same surface point is not brightened equally in
    # every frame, so per-frame brightening differs.
    assert np.ptp(diff.mean(axis=(1, 2, 3))) > 0
    cfg = SyntheticSceneConfig(**TINY, exposure_std=0.3)
    gains = exposure_gains(cfg, {2, 7})
    np.testing.assert_array_equal(gains[[2, 7]], 1.0)
    assert np.abs(np.log(gains[[0, 1, 3]])).min() > 0
    lit = generate_scene(cfg)
    np.testing.assert_array_equal(lit.images[[2, 7]], plain.images[[2, 7]])
    # A training frame is the plain frame times its gain (up to clipping and rounding).
    expected = np.clip(plain.images[0] * gains[0], 0, 255)
    # |round(x g) - round(x) g| <= 0.5 + 0.5 g per channel
    assert np.abs(lit.images[0] - expected).max() <= 0.5 + 0.5 * gains[0].max() + 1e-9


def test_real_capture_depth_holes_and_range():
    clean = dict(TINY, depth_noise=0.0, depth_edge_dropout=0.0)
    full = generate_scene(SyntheticSceneConfig(**clean))
    holes = generate_scene(SyntheticSceneConfig(**clean, depth_hole_rate=0.3, depth_max_m=3.0))
    invalid = holes.depths == 0
    far = full.depths > 3.0
    assert invalid[far].all()
    blob_share = invalid[~far].mean()
    assert 0.2 < blob_share < 0.4
    np.testing.assert_array_equal(holes.depths[~invalid], full.depths[~invalid])


def test_fill_holes_places_missing_depth_at_the_frames_max_depth(exact_scene):
    from types import SimpleNamespace

    _, data, _ = exact_scene
    depth = data.depths[0].clone()
    depth[:5, :7] = 0.0  # a hole in frame 0
    scene = SimpleNamespace(height=data.height, width=data.width, depths=depth[None], K=data.K[:1],
                            c2w=data.c2w[:1], images=data.images[0][None])
    kept, _ = backproject_frames(scene, [0])
    filled, cols = backproject_frames(scene, [0], fill_holes=True)
    assert len(kept) == scene.height * scene.width - 35 and len(filled) == scene.height * scene.width
    # The hole pixel (0, 0) lies on its ray at the frame's largest valid depth.
    from psplat.core.geometry import camera_to_world, pixel_rays

    ray = pixel_rays(scene.height, scene.width, scene.K[0], 1)[0, 0]
    expected = camera_to_world((ray * scene.depths[0].max())[None], scene.c2w[0])[0]
    torch.testing.assert_close(filled[0], expected)
    torch.testing.assert_close(cols[0], scene.images[0, 0, 0])


# ---------------------------------------------------------------- the house (scale benchmark scene)

HOUSE = dict(width=40, height=30, num_frames=12, layout="house", rooms=4, supersample=1)


def test_layout_options_keep_the_default_cache_key():
    # The default room's folder name (and so every cached scene) is what it was before `layout`.
    assert SyntheticSceneConfig().digest() == "98ff951d3b31e7cd"
    assert SyntheticSceneConfig(layout="room", rooms=6).digest() == SyntheticSceneConfig().digest()
    assert SyntheticSceneConfig(layout="house").digest() != SyntheticSceneConfig().digest()
    with pytest.raises(ValueError, match="layout"):
        SyntheticSceneConfig(layout="castle")
    with pytest.raises(ValueError, match="rooms"):
        SyntheticSceneConfig(layout="house", rooms=0)


def test_house_rooms_have_their_own_instances_and_each_frame_sees_one_room():
    scene = generate_scene(SyntheticSceneConfig(**HOUSE))
    plan = scene.plan
    assert len(plan.layouts) == 4 and np.bincount(plan.room).tolist() == [3, 3, 3, 3]
    ids = [sorted({int(i) for i in lay.instance_id if i > 0}) for lay in plan.layouts]
    assert ids == [list(range(1 + 14 * k, 15 + 14 * k)) for k in range(4)]  # 56 distinct things
    for lay in plan.layouts:  # objects and the flat table agree on the renumbered ids
        assert {o.instance_id for o in lay.objects if o.instance_id} == set(lay.instance_id[lay.instance_id > 0])
    W, D, H = (6.0, 5.0, 2.8)
    for f in range(len(scene.c2w)):
        k = plan.room[f]
        seen = set(np.unique(scene.gt_instance[f])) - {0}
        assert seen and seen <= set(ids[k]), f
        eye = scene.c2w[f, :3, 3] - plan.offsets[k]  # the camera stands inside its room
        assert (eye > 0).all() and (eye < (W, D, H)).all(), f
    # Rooms do not overlap in the world: neighbours are a wall's gap apart.
    o = plan.offsets
    for a in range(4):
        for b in range(a + 1, 4):
            assert np.abs(o[a, :2] - o[b, :2]).max() >= min(W, D) + 0.1


def test_house_rooms_differ_and_consecutive_rooms_are_neighbours():
    scene = generate_scene(SyntheticSceneConfig(**HOUSE))
    a, b = scene.plan.layouts[0], scene.plan.layouts[1]
    assert not np.allclose(a.center, b.center) and not np.allclose(a.color_a, b.color_a)
    steps = np.abs(np.diff(scene.plan.offsets, axis=0)).sum(1)
    assert np.allclose(steps, [6.2, 6.2, 5.2])  # snake order: right, right, up (then left)


def test_streamed_scene_equals_the_in_memory_one(tmp_path):
    """The cached entry point writes frame by frame (here in 2 worker processes): same files."""
    config = SyntheticSceneConfig(**HOUSE)
    a = _files(write_synthetic_scene(generate_scene(config), tmp_path / "a"))
    root = ensure_synthetic_scene(tmp_path / "cache", workers=2, progress=False, **HOUSE)
    assert root.name == config.digest()
    assert _files(root) == a
    default = _files(write_synthetic_scene(generate_scene(SyntheticSceneConfig(**TINY)), tmp_path / "b"))
    assert _files(ensure_synthetic_scene(tmp_path / "cache", progress=False, **TINY)) == default


def test_workers_start_from_a_script_without_a_main_guard(tmp_path):
    """A user's plain script (no `if __name__ == "__main__"`) builds a large scene in workers
    without re-running itself in each of them (which hangs a spawn pool)."""
    import subprocess
    import sys

    script = tmp_path / "build.py"
    script.write_text("from psplat.data.synthetic import ensure_synthetic_scene\n"
                      f"print(ensure_synthetic_scene({str(tmp_path / 'c')!r}, workers=2, progress=False, "
                      "width=40, height=30, num_frames=6))\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("\n") == 1 and len(list((tmp_path / "c").iterdir())) == 1
