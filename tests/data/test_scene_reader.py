"""Reader behaviour on tiny fixtures written in the real (ScanNet) layout by the writer."""

from __future__ import annotations

import functools
import json

import cv2
import numpy as np
import pytest
import torch

from psplat.core.geometry import backproject_frames
from psplat.data import scene_reader
from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.scene_reader import SceneFormatError, default_split, scale_intrinsics
from psplat.data.scene_writer import write_classes, write_frame, write_intrinsics, write_label, write_splits

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "chair", True)))
COLOR_WH, DEPTH_WH = (48, 36), (24, 18)  # colour at twice the depth resolution, as in ScanNet
K_COLOR = np.array([[40.0, 0, 24.0], [0, 40.0, 18.0], [0, 0, 1]])
N_FRAMES = 12  # names 0..11: numeric order puts "10" after "9"
# The fixture's depth and GT are at half the colour resolution on purpose (as ScanNet's), which
# the reader accepts only when asked to (equal sizes are the default).
load_scene = functools.partial(scene_reader.load_scene, lower_res_maps=True)
load_ground_truth = functools.partial(scene_reader.load_ground_truth, lower_res_maps=True)


def _frame_arrays(i: int) -> dict:
    """Smooth content (JPEG-friendly) that differs per frame."""
    w, h = COLOR_WH
    v, u = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    rgb = np.stack([u, v, 0.5 + 0.3 * np.sin(u * 3 + i)], -1)
    dw, dh = DEPTH_WH
    depth = 1.0 + 0.1 * i + np.mgrid[0:dh, 0:dw][1] * 0.01
    depth[0, 0] = 0.0  # an invalid pixel
    sem = np.ones((h, w), np.int64)
    inst = np.zeros((h, w), np.int64)
    sem[10:20, 5 + i:15 + i], inst[10:20, 5 + i:15 + i] = 2, 1 + i % 3
    gt_sem = np.ones((dh, dw), np.int64)
    gt_inst = np.zeros((dh, dw), np.int64)
    gt_sem[5:10, 3:8], gt_inst[5:10, 3:8] = 2, 7
    c2w = np.eye(4)
    c2w[:3, 3] = (0.1 * i, 0.0, -0.05 * i)
    return dict(color=rgb, depth=depth, c2w=c2w, pseudo_semantic=sem, pseudo_instance=inst,
                gt_semantic=gt_sem, gt_instance=gt_inst)


@pytest.fixture
def scene_dir(tmp_path):
    root = tmp_path / "scene"
    write_classes(root, CLASSES)
    write_intrinsics(root, K_COLOR, scale_intrinsics(K_COLOR, COLOR_WH, DEPTH_WH))
    for i in range(N_FRAMES):
        write_frame(root, str(i), color_ext=".jpg", **_frame_arrays(i))
    return root


def _upsample2(a: np.ndarray) -> np.ndarray:
    return np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)


def test_round_trip(scene_dir):
    scene = load_scene(scene_dir)
    assert scene.frame_names == [str(i) for i in range(N_FRAMES)]
    assert (scene.num_frames, scene.height, scene.width) == (N_FRAMES, 36, 48)
    assert scene.images.dtype == torch.float32 and scene.images.shape == (N_FRAMES, 36, 48, 3)
    assert scene.pseudo_semantic.dtype == torch.int64 and scene.pseudo_instance.dtype == torch.int64
    for i in range(N_FRAMES):
        ref = _frame_arrays(i)
        assert np.abs(scene.images[i].numpy() - ref["color"]).mean() < 0.02  # JPEG is lossy
        expected_depth = _upsample2(np.round(ref["depth"] * 1000) / 1000)
        np.testing.assert_allclose(scene.depths[i].numpy(), expected_depth, atol=1e-6)
        np.testing.assert_allclose(scene.c2w[i].numpy(), ref["c2w"], atol=1e-6)
        np.testing.assert_array_equal(scene.pseudo_semantic[i].numpy(), ref["pseudo_semantic"])
        np.testing.assert_array_equal(scene.pseudo_instance[i].numpy(), ref["pseudo_instance"])
    np.testing.assert_allclose(scene.K[0].numpy(), K_COLOR, atol=1e-6)
    assert scene.classes == CLASSES
    # No splits.json: index % 5 == 2 is held out.
    assert scene.test_ids == [2, 7] and scene.train_ids == [i for i in range(N_FRAMES) if i not in (2, 7)]


def test_resize_scales_intrinsics_and_samples_labels_at_pixel_centres(scene_dir):
    scene = load_scene(scene_dir, image_size=(24, 18))
    assert scene.images.shape == (N_FRAMES, 18, 24, 3)
    np.testing.assert_allclose(scene.K[0].numpy(), K_COLOR * np.array([[0.5], [0.5], [1]]), atol=1e-6)
    ref = _frame_arrays(3)
    np.testing.assert_array_equal(scene.pseudo_semantic[3].numpy(), ref["pseudo_semantic"][1::2, 1::2])
    np.testing.assert_allclose(scene.depths[3].numpy(), np.round(ref["depth"] * 1000) / 1000, atol=1e-6)


def test_ground_truth_is_read_apart_and_resized_to_colour(scene_dir):
    names = ["1", "10"]
    sem, inst = load_ground_truth(scene_dir, names)
    assert sem.shape == inst.shape == (2, 36, 48) and sem.dtype == inst.dtype == torch.int64
    np.testing.assert_array_equal(inst[1].numpy(), _upsample2(_frame_arrays(10)["gt_instance"]))
    sem_small, _ = load_ground_truth(scene_dir, names, image_size=(24, 18))
    np.testing.assert_array_equal(sem_small[0].numpy(), _frame_arrays(1)["gt_semantic"])


def test_splits_file_is_respected(scene_dir):
    write_splits(scene_dir, train=["0", "1", "3"], test=["10"])
    scene = load_scene(scene_dir)
    assert scene.train_ids == [0, 1, 3] and scene.test_ids == [10]


def test_split_naming_unknown_frame_raises(scene_dir):
    write_splits(scene_dir, train=["0", "1"], test=["99"])
    with pytest.raises(SceneFormatError, match=r"99"):
        load_scene(scene_dir)


def test_non_finite_pose_is_skipped_with_warning(scene_dir):
    pose = np.full((4, 4), -np.inf)
    np.savetxt(scene_dir / "pose" / "4.txt", pose)
    with pytest.warns(UserWarning, match=r"non-finite poses: 4\b"):
        scene = load_scene(scene_dir)
    assert "4" not in scene.frame_names and scene.num_frames == N_FRAMES - 1
    assert [scene.frame_names[i] for i in scene.test_ids] == ["2", "7"]  # split unshifted


@pytest.mark.parametrize("folder, name", [("depth", "5.png"), ("pose", "5.txt"),
                                          ("pseudo_instance", "5.png"), ("pseudo_semantic", "5.png")])
def test_missing_file_names_path_and_frame(scene_dir, folder, name):
    path = scene_dir / folder / name
    path.unlink()
    with pytest.raises(FileNotFoundError) as err:
        load_scene(scene_dir)
    assert str(path) in str(err.value) and "frame 5" in str(err.value)


def test_missing_ground_truth_names_path_and_frame(scene_dir):
    path = scene_dir / "gt_instance" / "3.png"
    path.unlink()
    with pytest.raises(FileNotFoundError, match="frame 3") as err:
        load_ground_truth(scene_dir, ["2", "3"])
    assert str(path) in str(err.value)


def test_unreadable_file_raises(scene_dir):
    path = scene_dir / "depth" / "6.png"
    path.write_bytes(b"not a png")
    with pytest.raises(SceneFormatError, match="frame 6") as err:
        load_scene(scene_dir)
    assert str(path) in str(err.value)


def test_size_mismatch_names_file_frame_and_sizes(scene_dir):
    path = scene_dir / "depth" / "8.png"
    cv2.imwrite(str(path), np.full((20, 30), 1000, np.uint16))
    with pytest.raises(SceneFormatError) as err:
        load_scene(scene_dir)
    msg = str(err.value)
    assert str(path) in msg and "frame 8" in msg and "30x20" in msg and "24x18" in msg


def test_label_id_beyond_class_table(scene_dir):
    path = scene_dir / "pseudo_semantic" / "9.png"
    labels = _frame_arrays(9)["pseudo_semantic"]
    labels[0, 0] = 7
    write_label(path, labels)
    with pytest.raises(SceneFormatError) as err:
        load_scene(scene_dir)
    msg = str(err.value)
    assert str(path) in msg and "frame 9" in msg and "7" in msg and "3 classes" in msg


def test_gt_label_id_beyond_class_table(scene_dir):
    labels = _frame_arrays(2)["gt_semantic"]
    labels[1, 1] = 300  # needs 16 bits: also checks nothing truncates to 8-bit
    write_label(scene_dir / "gt_semantic" / "2.png", labels)
    with pytest.raises(SceneFormatError, match="300"):
        load_ground_truth(scene_dir, ["2"])


def test_eight_bit_label_png_reads_as_ids(scene_dir):
    ref = _frame_arrays(1)["pseudo_instance"]
    assert cv2.imwrite(str(scene_dir / "pseudo_instance" / "1.png"), ref.astype(np.uint8))
    scene = load_scene(scene_dir)
    np.testing.assert_array_equal(scene.pseudo_instance[1].numpy(), ref)


def test_label_written_as_uint16(tmp_path):
    path = write_label(tmp_path / "l.png", np.array([[0, 300], [65535, 2]]))
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.tolist() == [[0, 300], [65535, 2]]


def test_colour_coded_label_png_is_rejected(scene_dir):
    path = scene_dir / "pseudo_instance" / "0.png"
    cv2.imwrite(str(path), np.zeros((36, 48, 3), np.uint8))
    with pytest.raises(SceneFormatError, match="single-channel") as err:
        load_scene(scene_dir)
    assert str(path) in str(err.value) and "frame 0" in str(err.value)


def test_missing_class_table(scene_dir):
    (scene_dir / "classes.json").unlink()
    with pytest.raises(FileNotFoundError, match="classes.json"):
        load_scene(scene_dir)


def test_malformed_splits(scene_dir):
    (scene_dir / "splits.json").write_text(json.dumps({"train": ["0"]}))
    with pytest.raises(SceneFormatError, match="splits"):
        load_scene(scene_dir)


def test_default_split_holds_out_every_fifth():
    train, test = default_split([str(i) for i in range(10)])
    assert test == ["2", "7"] and len(train) == 8


def test_backproject_frames(scene_dir):
    scene = load_scene(scene_dir)
    pts, cols = backproject_frames(scene, [0, 1])
    valid = int((scene.depths[:2] > 0).sum())
    assert pts.shape == cols.shape == (valid, 3)
    # Frame 0 has the identity pose: its points are camera points, z = depth.
    z0 = scene.depths[0][scene.depths[0] > 0]
    torch.testing.assert_close(pts[: z0.numel(), 2], z0)
    # Pixel (0.5, 0.5) centre convention: the first valid pixel of row 0 is column 2 (0, 1 invalid).
    u = 2 + 0.5
    torch.testing.assert_close(pts[0, 0], (u - 24.0) / 40.0 * z0[0])
    sub, _ = backproject_frames(scene, [0], stride=3, max_points=50, seed=1)
    again, _ = backproject_frames(scene, [0], stride=3, max_points=50, seed=1)
    assert sub.shape == (50, 3) and torch.equal(sub, again)
