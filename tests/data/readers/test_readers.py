"""Each reader reads back a scene written in its layout (by tests/data/readers/writers.py) equal
to the source: poses (1e-6), intrinsics, images, labels, splits; plus the pose-convention guard."""

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy.spatial import cKDTree

from psplat.data.readers import read_scene
from psplat.data.readers.scannetpp import WORLD_FROM_COLMAP

LAYOUTS = ["panoptic_lifting", "colmap", "nerfstudio", "scannetpp_iphone", "scannetpp_dslr"]
JPEG = {"panoptic_lifting", "scannetpp_iphone", "scannetpp_dslr"}


def _read(layouts, name, **extra):
    root, overrides, stem = layouts[name]
    kind = name.split("_")[0] if name.startswith("scannetpp") else name
    cfg = OmegaConf.create({"reader": {"_target_": f"psplat.data.readers.{kind}.read"}, "root": str(root), "image_size": None, **overrides, **extra})
    return read_scene(cfg), stem


def _world(name):
    """The layout's world frame relative to the source's (ScanNet++ DSLR: the toolkit's permutation)."""
    W = np.eye(4)
    if name == "scannetpp_dslr":
        W[:3, :3] = WORLD_FROM_COLMAP
    return W


def _same_segments(a: np.ndarray, b: np.ndarray) -> bool:
    """a and b [H, W] split the frame into the same segments (ids may differ, 0 stays 0)."""
    pairs = set(zip(a.ravel().tolist(), b.ravel().tolist()))
    return (len({p[0] for p in pairs}) == len(pairs) == len({p[1] for p in pairs})
            and all((x == 0) == (y == 0) for x, y in pairs))


@pytest.mark.parametrize("name", LAYOUTS)
def test_reader_reads_back_the_source(layouts, source, name):
    scene, stem = _read(layouts, name)
    assert scene.frame_names == [stem(f) for f in source.frames]
    W = _world(name)
    for i, f in enumerate(source.frames):
        np.testing.assert_allclose(scene.c2w[i].double().numpy(), W @ source.c2w[f], atol=1e-6)
        np.testing.assert_allclose(scene.K[i].double().numpy(), source.K, atol=1e-5)
        rgb = (scene.images[i].numpy() * 255).round()
        err = np.abs(rgb - source.color(f))
        if name in JPEG:  # lossy (quality 100, chroma subsampled): close on average
            assert err.mean() < 4, err.mean()  # a channel swap or shift gives tens
        else:
            assert err.max() == 0
        np.testing.assert_array_equal(scene.pseudo_semantic[i].numpy(), source.label("pseudo_semantic", f))
        inst = scene.pseudo_instance[i].numpy()
        if name == "panoptic_lifting":  # sequence-unique ids, read at full width (> 255)
            assert inst.max() >= 1000 or inst.max() == 0
        assert _same_segments(inst, source.label("pseudo_instance", f))
        if scene.has_depth and name != "scannetpp_iphone":
            np.testing.assert_allclose(scene.depths[i].numpy(), source.depth(f), atol=1e-6)
    assert [scene.frame_names[i] for i in scene.test_ids] == [stem(f) for f in source.test]
    assert [scene.frame_names[i] for i in scene.train_ids] == [stem(f) for f in source.train]
    assert scene.classes.thing_ids == [c for c in range(scene.classes.num_classes)
                                       if c in set(scene.classes.thing_ids)]
    gt_sem, gt_inst = scene.load_ground_truth(scene.test_ids)  # through the layout's own reader
    for k, i in enumerate(scene.test_ids):
        f = source.frames[i]
        np.testing.assert_array_equal(gt_sem[k].numpy(), source.label("gt_semantic", f))
        np.testing.assert_array_equal(gt_inst[k].numpy(), source.label("gt_instance", f))


def test_iphone_depth_is_lower_res_and_resized_nearest(layouts, source):
    scene, _ = _read(layouts, "scannetpp_iphone")
    d = scene.depths[0].numpy()
    assert d.shape == source.depth(source.frames[0]).shape
    # nearest upsampling of the half-res map: each 2x2 block holds one source value
    np.testing.assert_allclose(d[::2, ::2], source.depth(source.frames[0])[::2, ::2], atol=1e-6)
    np.testing.assert_array_equal(d[::2, ::2], d[1::2, 1::2])


def test_dslr_has_no_depth_but_points_in_the_cameras_world(layouts, source):
    scene, _ = _read(layouts, "scannetpp_dslr")
    assert not scene.has_depth and float(scene.depths[0].abs().sum()) == 0.0
    pts = scene.points.double().numpy()
    expected, _ = source.points()
    assert pts.shape == expected.shape
    dist, _ = cKDTree(expected @ WORLD_FROM_COLMAP.T).query(pts)  # pycolmap keeps its own order
    assert dist.max() < 1e-5


def _backproject(depth, K, c2w):
    h, w = depth.shape
    v, u = np.meshgrid(np.arange(h) + 0.5, np.arange(w) + 0.5, indexing="ij")
    ok = depth > 0
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)[ok]
    return cam @ c2w[:3, :3].T + c2w[:3, 3]


def _surface_gap(points, depth, K, c2w):
    """|z - depth(u, v)| of world points seen by a camera, depth sampled bilinearly at the pixel
    they project to (pixel centres at +0.5): the distance to that camera's surface along z."""
    from scipy.ndimage import map_coordinates

    w2c = np.linalg.inv(c2w)
    cam = points @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[:, 2]
    u = K[0, 0] * cam[:, 0] / z + K[0, 2] - 0.5  # -> array index coordinates
    v = K[1, 1] * cam[:, 1] / z + K[1, 2] - 0.5
    h, w = depth.shape
    inside = (z > 0.1) & (u >= 0) & (v >= 0) & (u <= w - 1) & (v <= h - 1)
    d = map_coordinates(depth, [v[inside], u[inside]], order=1)
    near = map_coordinates((depth > 0).astype(float), [v[inside], u[inside]], order=1) == 1
    return np.abs(z[inside] - d)[near]


@pytest.mark.parametrize("name", ["scannet"] + LAYOUTS)
def test_pose_convention_guard_overlapping_frames_land_on_one_surface(layouts, source, name):
    """Back-projected depth of frame a lands on frame b's depth surface (median gap of a few mm);
    a camera axis flip or a wrong world permutation would put it metres away."""
    if name == "scannet":
        cfg = OmegaConf.create({"reader": {"_target_": "psplat.data.readers.scannet.read"}, "root": str(source.root), "image_size": None,
                                "pixel_centre": "half"})
        scene = read_scene(cfg)
    else:
        scene, _ = _read(layouts, name)
    a, b = 3, 4
    depth = lambda i: (scene.depths[i].double().numpy() if scene.has_depth and name != "scannetpp_iphone"
                       else source.depth(source.frames[i]).astype(np.float64))  # depth-free: the source's
    Ka, Kb = scene.K[a].double().numpy(), scene.K[b].double().numpy()
    pa = _backproject(depth(a), Ka, scene.c2w[a].double().numpy())
    gap = _surface_gap(pa, depth(b), Kb, scene.c2w[b].double().numpy())
    assert gap.size > 100, "the two frames must overlap"
    assert np.median(gap) < 0.003, np.median(gap)
    # the guard can fail: frame b with its camera y and z axes flipped (the classic OpenGL slip)
    pa_bad = _backproject(depth(a), Ka, scene.c2w[a].double().numpy() @ np.diag([1.0, -1.0, -1.0, 1.0]))
    gap_bad = _surface_gap(pa_bad, depth(b), Kb, scene.c2w[b].double().numpy())
    assert gap_bad.size < 100 or np.median(gap_bad) > 0.05, np.median(gap_bad)
