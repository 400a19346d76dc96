"""Editing, per-object export and click-to-select on the shared short run of the embedded scene."""

import copy
import json

import cv2
import numpy as np
import pytest
import torch

from psplat.core.ply import read_gaussian_ply
from psplat.eval import EvalConfig
from psplat.losses.photometric import psnr
from psplat.predict.objects import GaussianLabels, gaussian_labels, object_table
from psplat.predict.pipeline import render_frames
from psplat.tools.edit import edit_module, removal_mask
from psplat.tools.export_objects import export_objects
from psplat.tools.view.pick import pick_object


def render_test_frames(module, scene):
    # Held-out frames, query_class fusion, ids = one object per query, as psplat.predict.objects gives
    # them without a grouping (these tests call edit / export without Run.groups; the grouped
    # objects have their own tests in test_object_groups.py), so the grouping is off here too.
    return render_frames(module, scene, EvalConfig(gaussian_grouping=None, merge_split_queries=None))


STANDARD_PLY = ({"x", "y", "z", "nx", "ny", "nz", "opacity"} | {f"f_dc_{i}" for i in range(3)}
                | {f"scale_{i}" for i in range(3)} | {f"rot_{i}" for i in range(4)})


@pytest.fixture(scope="module")
def before(loaded_run):
    """Held-out renders of the unedited run, and its objects by held-out pixel count."""
    frames = render_test_frames(loaded_run.module, loaded_run.scene)
    ids, counts = torch.unique(torch.stack([f["panoptic_instance"] for f in frames]), return_counts=True)
    by_pixels = [int(i) for i, _ in sorted(zip(ids.tolist(), counts.tolist()), key=lambda t: -t[1]) if i > 0]
    return frames, by_pixels


def _edited(run, **edit):
    module = copy.deepcopy(run.module)
    classes = run.scene.classes
    note = edit_module(module, classes.thing_ids, classes.names, **edit)
    return module, note, render_test_frames(module, run.scene)


def _dilated(mask: torch.Tensor, px: int = 3) -> torch.Tensor:
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return torch.from_numpy(cv2.dilate(mask.numpy().astype(np.uint8), k) > 0)


def test_remove_deletes_the_object_and_leaves_the_rest_of_the_picture(loaded_run, before):
    frames0, objects = before
    target = objects[0]
    module, note, frames1 = _edited(loaded_run, remove=str(target))
    assert note["gaussians_after"] < note["gaussians_before"]
    former = sum(int((f["panoptic_instance"] == target).sum()) for f in frames0)
    left = sum(int((f["panoptic_instance"] == target).sum()) for f in frames1)
    assert former > 100 and left < 0.02 * former
    checked = 0
    for f0, f1 in zip(frames0, frames1):
        outside = ~_dilated(f0["panoptic_instance"] == target)
        if outside.all():  # object not in this frame: the picture must be the same
            assert torch.equal(f0["rgb"], f1["rgb"])
        else:
            # 37.8 dB measured on this fixture with the labels-only warp term (issue 32); 40 held with
            # the old term, whose gradient also moved the Gaussians
            assert float(psnr(f1["rgb"][outside], f0["rgb"][outside])) > 35.0
            checked += 1
    assert checked >= 1


def test_keep_renders_only_the_object_with_its_former_mask(loaded_run, before):
    frames0, objects = before
    target = objects[0]
    _, _, frames1 = _edited(loaded_run, keep=str(target))
    inter = union = stray = 0
    for f0, f1 in zip(frames0, frames1):
        was = f0["panoptic_instance"] == target
        now = f1["alpha"] > 0.5
        inter, union = inter + int((was & now).sum()), union + int((was | now).sum())
        stray += int((now & ~_dilated(was)).sum())
        assert set(f1["panoptic_instance"][now].unique().tolist()) <= {target}  # nothing else
    assert inter / union > 0.8
    assert stray <= 0.01 * union


def test_floaters_inside_the_hull_go_with_the_object():
    """Planted: an object on a cube's corners; a weak same-class Gaussian inside its hull goes,
    one outside stays, and stuff inside stays."""
    corners = torch.tensor([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=torch.float)
    means = torch.cat([corners, torch.tensor([[0.5, 0.5, 0.5], [3.0, 0.5, 0.5], [0.4, 0.6, 0.5]])])
    n = means.shape[0]
    probs = torch.zeros(n, 2)
    probs[:8, 0] = 1.0  # the object (query 0 -> id 1)
    probs[8:, 0], probs[8:, 1] = 0.3, 0.7  # weakly the object, mostly query 1
    semantic = torch.full((n,), 5)
    semantic[10] = 2  # stuff inside the hull
    instance = torch.where(semantic == 5, probs.argmax(-1) + 1, torch.zeros(n, dtype=torch.long))
    labels = GaussianLabels(semantic, instance, probs, torch.tensor([5, 5]))
    gone = removal_mask(labels, means, {1}, set())
    assert gone.tolist() == [True] * 8 + [True, False, False]
    assert removal_mask(labels, means, {1}, set(), floaters=False).tolist() == [True] * 8 + [False] * 3
    assert removal_mask(labels, means, {1}, set(), floater_prob=0.5).tolist() == [True] * 8 + [False] * 3


def test_export_writes_standard_plys_that_add_up_to_the_scene(loaded_run, tmp_path):
    run = loaded_run
    entries = export_objects(run.module, run.scene.classes, tmp_path / "objects")
    assert json.loads((tmp_path / "objects" / "objects.json").read_text()) == entries
    assert sum(e["count"] for e in entries) == run.module.store.num_gaussians
    labels = gaussian_labels(run.module, run.scene.classes.thing_ids)
    table = {o.id: o for o in object_table(labels, run.scene.classes.names)}
    assert {e["id"] for e in entries} == set(table) | {0}
    for e in entries:
        ply = read_gaussian_ply(tmp_path / "objects" / e["file"])
        # the standard 3DGS set (+ f_rest_* when the run has SH bands) and the two label properties
        assert {k for k in ply if not k.startswith("f_rest_")} == STANDARD_PLY | {"class_id", "instance_id"}
        assert len(ply["x"]) == e["count"]
        assert set(ply["instance_id"].tolist()) == {e["id"]}
        if e["id"]:
            assert e["count"] == table[e["id"]].count and e["class"] == table[e["id"]].class_name
            xyz = np.stack([ply["x"], ply["y"], ply["z"]], 1)
            np.testing.assert_allclose(xyz.min(0), e["bbox_min"], atol=1e-5)
            np.testing.assert_allclose(xyz.mean(0), e["centroid"], atol=1e-4)


def test_click_selects_the_object_under_the_cursor(loaded_run, before):
    run = loaded_run
    frames0, objects = before
    labels = gaussian_labels(run.module, run.scene.classes.thing_ids)
    rng = np.random.default_rng(0)
    hits = total = 0
    for k, f in enumerate(frames0):
        i = run.scene.test_ids[k]
        cam = run.module.camera_of({"image": run.scene.images[i], "c2w": run.scene.c2w[i], "K": run.scene.K[i]})
        for obj in objects[:4]:
            ys, xs = torch.nonzero(f["panoptic_instance"] == obj, as_tuple=True)
            for j in rng.permutation(len(ys))[:10]:
                hits += pick_object(run.module, labels.instance, cam, int(xs[j]), int(ys[j])) == obj
                total += 1
    assert total >= 50 and hits / total >= 0.95, f"{hits}/{total}"


def test_pixel_weights_match_the_full_frame_render():
    """The 1x1-camera trick against the whole image's blend weights (identity channels)."""
    from types import SimpleNamespace

    from psplat.bases.base import GaussianGeometry
    from psplat.core.cameras import Camera
    from psplat.rasterizers import TorchRasterizer
    from psplat.tools.view.pick import pixel_weights, top_gaussian

    g = torch.Generator().manual_seed(0)
    n = 12
    means = torch.cat([torch.rand(n, 2, generator=g) * 1.2 - 0.6, 2 + torch.rand(n, 1, generator=g) * 2], 1)
    quats = torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=-1)
    geom = GaussianGeometry(means, quats, 0.05 + 0.2 * torch.rand(n, 3, generator=g),
                            0.3 + 0.6 * torch.rand(n, generator=g), torch.rand(n, 3, generator=g))
    module = SimpleNamespace(params=None, base=SimpleNamespace(activate=lambda p: geom),
                             rasterizer=TorchRasterizer())
    w, h = 40, 30
    cam = Camera(torch.eye(4), torch.tensor([[30.0, 0, 20.0], [0, 30.0, 15.0], [0, 0, 1]]), w, h)
    proj = module.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, cam)
    full = module.rasterizer.render(proj, torch.eye(proj.num_visible)).channels  # [H, W, M]
    checked = 0
    for v in range(0, h, 3):
        for u in range(0, w, 3):
            ref = torch.zeros(n)
            ref[proj.ids] = full[v, u]
            ids, wts = pixel_weights(module, cam, u, v)
            got = torch.zeros(n)
            got[ids] = wts
            torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-4)
            top = top_gaussian(module, cam, u, v)
            assert top == (int(ref.argmax()) if ref.max() > 0 else None)
            checked += ref.max() > 0
    assert checked > 20
