"""One test per bad-input row of issue 9 that must fail at load (before any training): each
breaks one thing in the tiny scene and checks the error names the file, frame or key."""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

from psplat.data.checks import SceneFormatError
from psplat.data.scene_reader import load_scene
from psplat.data.scene_writer import write_label, write_pose, write_splits
from tests.reliability.scenes import CLASSES, H, W, pose


def _raises(root, exc=(SceneFormatError, FileNotFoundError), **kw) -> str:
    with pytest.raises(exc) as err:
        load_scene(root, **kw)
    return str(err.value)


# -------------------------------------------------------------------------------- images

@pytest.mark.parametrize("damage", ["truncate", "bitflip"])
def test_corrupt_jpeg_colour_names_the_file(scene, damage):
    path = scene / "color" / "4.jpg"
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        raw = raw[: len(raw) * 2 // 3]
    else:  # a flipped byte in the entropy-coded data that forms a restart marker: libjpeg warns
        sos = raw.find(b"\xff\xda")
        raw[sos + 60], raw[sos + 61] = 0xFF, 0xD3
    path.write_bytes(bytes(raw))
    # The damaged file still decodes to an image (grey / shifted rows): the old reader took it.
    assert cv2.imread(str(path)) is not None
    msg = _raises(scene)
    assert str(path) in msg and "corrupt" in msg and "frame 4" in msg


@pytest.mark.parametrize("folder, shape", [("depth", (W, H)),             # transposed
                                           ("pseudo_semantic", (H, 2 * W)),  # other aspect ratio
                                           ("pseudo_instance", (W, H))])
def test_map_of_other_size_than_its_colour_names_the_file(scene, folder, shape):
    # Every frame's map has the same wrong size, so only the comparison with colour can catch it.
    for i in range(12):
        path = scene / folder / f"{i}.png"
        m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(path), cv2.resize(m, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST))
    msg = _raises(scene)
    assert str(scene / folder / "0.png") in msg and f"{W}x{H}" in msg
    # Not even the explicit lower-resolution option accepts a changed aspect ratio.
    _raises(scene, lower_res_maps=True)


def test_lower_resolution_depth_only_with_the_option(scene):
    for i in range(12):
        path = scene / "depth" / f"{i}.png"
        m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(path), m[::2, ::2])
    assert "lower_res_maps" in _raises(scene)
    assert load_scene(scene, lower_res_maps=True).depths.shape == (12, H, W)


def test_png_and_jpg_of_one_frame_is_an_error(scene):
    cv2.imwrite(str(scene / "color" / "5.png"), cv2.imread(str(scene / "color" / "5.jpg")))
    msg = _raises(scene)
    assert "frame 5" in msg and "5.jpg" in msg and "5.png" in msg


# -------------------------------------------------------------------------------- poses, intrinsics

@pytest.mark.parametrize("kind", ["scale2", "bottom_row_2"])
def test_non_rigid_pose_names_the_frame(scene, kind):
    c2w = pose(3)
    if kind == "scale2":
        c2w[:3, :3] *= 2
    else:
        c2w[3, 3] = 2.0
    write_pose(scene, "3", c2w)
    msg = _raises(scene)
    assert "frame 3" in msg and str(scene / "pose" / "3.txt") in msg


def test_singular_pose_names_the_frame_at_load(scene):
    c2w = pose(6)
    c2w[:3, 2] = 0.0  # a zero column: np.linalg.inv would raise LinAlgError mid-training
    write_pose(scene, "6", c2w)
    msg = _raises(scene)
    assert "frame 6" in msg and "singular" in msg


@pytest.mark.parametrize("K", [np.diag([-50.0, 50.0, 1.0]), np.zeros((3, 3)),
                               np.array([[0.0, 0, 32], [0, 50, 24], [0, 0, 1]]),
                               np.array([[50.0, 0, 500], [0, 50, 24], [0, 0, 1]])],
                         ids=["negative_fx", "all_zero", "fx_zero", "principal_point_outside"])
def test_bad_intrinsics_name_the_file(scene, K):
    if K[0, 2] == 0 and K[0, 0] < 0:
        K = K.copy()
        K[:2, 2] = (W / 2, H / 2)
    full = np.eye(4)
    full[:3, :3] = K
    path = scene / "intrinsic" / "intrinsic_color.txt"
    np.savetxt(path, full)
    assert str(path) in _raises(scene)


def test_nan_poses_on_every_test_frame_is_an_error_at_load(scene):
    for f in ("2", "7"):  # the default split's test frames
        write_pose(scene, f, np.full((4, 4), np.nan))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        msg = _raises(scene)
    assert "test split is empty" in msg


# -------------------------------------------------------------------------------- frames and splits

def test_missing_colour_frame_without_splits_is_an_error(scene):
    (scene / "color" / "4.jpg").unlink()
    msg = _raises(scene)
    assert "frame 4" in msg and "splits.json" in msg


def test_duplicate_frame_in_a_split_is_an_error(scene):
    write_splits(scene, ["0", "1", "3", "3", "4"], ["2"])
    msg = _raises(scene)
    assert str(scene / "splits.json") in msg and "'3'" in msg and "train" in msg


def test_empty_train_split_is_an_error(scene):
    write_splits(scene, [], ["2", "7"])
    msg = _raises(scene)
    assert str(scene / "splits.json") in msg and "train split is empty" in msg


# -------------------------------------------------------------------------------- classes and GT

def test_thing_flag_given_as_a_string_is_an_error(scene):
    table = CLASSES.to_json()
    table[3]["thing"] = "false"
    (scene / "classes.json").write_text(json.dumps(table))
    msg = _raises(scene, exc=ValueError)
    assert str(scene / "classes.json") in msg and "boolean" in msg and "'false'" in msg


@pytest.mark.parametrize("damage", ["missing", "wrong_size", "class_out_of_range"])
def test_bad_ground_truth_of_a_test_frame_fails_at_load(scene, damage):
    path = scene / "gt_semantic" / "7.png"  # frame 7 is held out
    if damage == "missing":
        path.unlink()
    elif damage == "wrong_size":
        write_label(path, np.ones((H // 2, W), np.int64))
    else:
        write_label(path, np.full((H, W), 9, np.int64))
    msg = _raises(scene)
    assert str(path) in msg and "frame 7" in msg


@pytest.mark.parametrize("what", ["missing", "empty", "file"])
def test_bad_data_root_says_the_root_is_wrong(tmp_path, what):
    from omegaconf import OmegaConf

    from psplat.train.job import load_scene_from_config

    root = tmp_path / "scene"
    if what == "empty":
        root.mkdir()
    elif what == "file":
        root.write_text("not a scene")
    cfg = OmegaConf.create({"reader": {"_target_": "psplat.data.readers.scannet.read"}, "root": str(root), "image_size": None})
    with pytest.raises((FileNotFoundError, SceneFormatError)) as err:
        load_scene_from_config(OmegaConf.create({"data": cfg}))
    msg = str(err.value)
    assert f"data.root={root}" in msg and "classes.json not found" not in msg and "{{" not in msg
