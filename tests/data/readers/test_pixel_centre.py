"""Pixel-centre conventions, per reader: a known 3D point must land on the pixel its layout's
own convention puts it on, in psplat's renders (pixel centres at +0.5).

References (independent of the readers): ScanNet / OpenCV and Panoptic Lifting cast the ray of
pixel (u, v) through ((u - cx) / fx, (v - cy) / fy, 1) with u, v integers (panopli's
create_grid = linspace(0, W - 1, W)); COLMAP's own projection (pycolmap img_from_cam) and
nerfstudio put the centre of pixel (u, v) at (u + 0.5, v + 0.5).
"""

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from psplat.core.cameras import Camera
from psplat.data import scene_writer
from psplat.data.classes import ClassInfo, ClassTable
from psplat.data.readers import read_scene
from psplat.rasterizers.torch_3dgs import TorchRasterizer

W, H, U, V = 40, 30, 10, 7  # the target pixel: column 10, row 7
FX = FY = 30.0


def _render_argmax(point: np.ndarray, K: torch.Tensor, w: int = W, h: int = H) -> tuple[int, int]:
    """Splat one tiny Gaussian at `point` (camera at the origin) -> (row, col) of its brightest pixel."""
    cam = Camera(torch.eye(4), K.float(), w, h)
    r = TorchRasterizer()
    means = torch.tensor(point, dtype=torch.float32)[None]
    proj = r.project(means, torch.tensor([[1.0, 0, 0, 0]]), torch.full((1, 3), 0.002), torch.ones(1), cam)
    out = r.render(proj, torch.ones(len(proj.ids), 1))
    img = out.channels[..., 0]
    k = int(img.argmax())
    return k // w, k % w


def _scannet_fixture(root, K_file):
    classes = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "chair", True)))
    for f in range(5):
        scene_writer.write_frame(root, str(f), color=np.zeros((H, W, 3), np.uint8),
                                 depth=np.ones((H, W)), c2w=np.eye(4),
                                 pseudo_semantic=np.zeros((H, W), np.uint16),
                                 pseudo_instance=np.zeros((H, W), np.uint16))
    scene_writer.write_intrinsics(root, K_file)
    scene_writer.write_classes(root, classes)


def test_scannet_integer_centres_land_on_their_pixel(tmp_path):
    cx, cy = 19.5, 14.5  # OpenCV-style principal point of a 40x30 image
    K_file = np.array([[FX, 0, cx], [0, FY, cy], [0, 0, 1]])
    _scannet_fixture(tmp_path, K_file)
    z = 2.0
    point = np.array([(U - cx) / FX * z, (V - cy) / FY * z, z])  # on the ray of integer pixel (U, V)
    read = lambda centre: read_scene(OmegaConf.create({"reader": {"_target_": "psplat.data.readers.scannet.read"}, "root": str(tmp_path), "image_size": None,
                                                       "pixel_centre": centre}))
    scene = read("integer")
    K = scene.K[0].double()
    u = float(K[0, 0] * point[0] / z + K[0, 2])
    assert u == pytest.approx(U + 0.5) and float(K[1, 1] * point[1] / z + K[1, 2]) == pytest.approx(V + 0.5)
    assert _render_argmax(point, scene.K[0]) == (V, U)
    # read as if the file were in psplat's convention, the point is half a pixel off: the
    # render peak falls between pixels (the half-pixel error the issue saw on a real scan)
    K_half = read("half").K[0].double()
    assert float(K_half[0, 0] * point[0] / z + K_half[0, 2]) == pytest.approx(U)


def test_panoptic_lifting_ray_grid_lands_on_its_pixel(layouts):
    scene = read_scene(OmegaConf.create({"reader": {"_target_": "psplat.data.readers.panoptic_lifting.read"}, "root": str(layouts["panoptic_lifting"][0]),
                                         "image_size": None}))
    K_file = np.loadtxt(layouts["panoptic_lifting"][0] / "intrinsic" / "intrinsic_color.txt")[:3, :3]
    z = 1.5
    # panopli.py: directions = ((i - cx) / fx, (j - cy) / fy, 1) over i = 0..W-1
    point = np.array([(U - K_file[0, 2]) / K_file[0, 0] * z, (V - K_file[1, 2]) / K_file[1, 1] * z, z])
    assert _render_argmax(point, scene.K[0]) == (V, U)


def test_colmap_centres_agree_with_pycolmap_projection(layouts):
    import pycolmap

    root = layouts["colmap"][0]
    scene = read_scene(OmegaConf.create({"reader": {"_target_": "psplat.data.readers.colmap.read"}, "root": str(root), "image_size": None}))
    rec = pycolmap.Reconstruction(str(root / "sparse" / "0"))
    cam = next(iter(rec.cameras.values()))
    point = np.array([0.1, -0.05, 1.3])
    uv = np.asarray(cam.img_from_cam(point[None]))[0]  # COLMAP's own pixel coordinates
    K = scene.K[0].double().numpy()
    np.testing.assert_allclose(K[:2, :2] @ (point[:2] / point[2]) + K[:2, 2], uv, atol=1e-9)
    h, w = scene.height, scene.width
    row, col = int(np.floor(uv[1])), int(np.floor(uv[0]))
    assert 0 <= row < h and 0 <= col < w
    assert _render_argmax(point, scene.K[0], w, h) == (row, col)  # the pixel whose square holds uv
