"""Compact scene storage (psplat/data/frames.py) and data.frame_stride."""

import numpy as np
import torch
from omegaconf import OmegaConf

from psplat.data.frames import FrameBuffer
from psplat.data.readers import read_scene


def test_frame_buffer_is_lossless_compact_and_grows_label_dtypes():
    buf = FrameBuffer(3, (4, 2))
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (3, 2, 4, 3), dtype=np.uint8)
    depth = np.round(rng.uniform(0.2, 9.0, (3, 2, 4)), 3).astype(np.float32)
    depth[0, 0, 0] = 0.0
    sem = np.array([[[1, 2, 3, 4], [0, 0, 5, 6]]] * 3)
    inst = np.zeros((3, 2, 4), np.int64)
    inst[1, 0, 0], inst[2, 1, 3] = 300, 70000  # frame 1 needs uint16, frame 2 int32
    for i in range(3):
        buf.put(i, rgb[i], depth[i], sem[i], inst[i])
    s = buf.stacks()
    assert s["images"].numpy().dtype == np.uint8 and s["depths"].numpy().dtype == np.uint16
    assert s["pseudo_semantic"].numpy().dtype == np.uint8 and s["pseudo_instance"].numpy().dtype == np.int32
    assert s["images"][1].dtype == torch.float32 and s["pseudo_instance"][2].dtype == torch.int64
    np.testing.assert_array_equal((s["images"][:].numpy() * 255).round(), rgb)
    np.testing.assert_allclose(s["depths"][:].numpy(), depth, atol=5e-4)
    np.testing.assert_array_equal(s["pseudo_instance"][:].numpy(), inst)  # earlier frames kept
    np.testing.assert_array_equal(s["pseudo_semantic"][torch.tensor([2, 0])].numpy(), sem[[2, 0]])
    assert s["depths"][0, ::2, ::2].shape == (1, 2) and s["images"].shape == (3, 2, 4, 3) and len(s["images"]) == 3


def test_frame_stride_keeps_every_nth_frame_and_its_split(source):
    cfg = lambda stride: OmegaConf.create({"reader": {"_target_": "psplat.data.readers.scannet.read"}, "root": str(source.root), "image_size": None,
                                           "pixel_centre": "half", "frame_stride": stride})
    full, thin = read_scene(cfg(1)), read_scene(cfg(3))
    assert thin.frame_names == full.frame_names[::3]
    test = {full.frame_names[i] for i in full.test_ids}
    assert {thin.frame_names[i] for i in thin.test_ids} == test & set(thin.frame_names)
    np.testing.assert_array_equal(thin.images[1].numpy(), full.images[3].numpy())


def test_sharpest_of_keeps_the_unblurred_frame_of_each_window(tmp_path):
    import cv2

    from psplat.data.readers.common import sharpest_in_windows

    rng = np.random.default_rng(1)
    sharp = (rng.random((40, 50, 3)) * 255).astype(np.uint8)
    paths = []
    for i in range(6):  # windows of 3: frames 1 and 5 are the sharp ones
        img = sharp if i in (1, 5) else cv2.GaussianBlur(sharp, (7, 7), 2.0)
        paths.append(tmp_path / f"{i}.png")
        cv2.imwrite(str(paths[-1]), img)
    assert sharpest_in_windows(paths, 3) == [1, 5]
