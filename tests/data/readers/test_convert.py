"""python -m psplat.data.convert writes a layout's scene in the ScanNet layout; data=scannet
reads it back equal (poses, intrinsics incl. the pixel-centre convention, images, labels, splits)."""

import numpy as np
from omegaconf import OmegaConf

from psplat.data.convert import main
from psplat.data.readers import read_scene


def _read(kind, root, **extra):
    return read_scene(OmegaConf.create({"reader": {"_target_": f"psplat.data.readers.{kind}.read"}, "root": str(root), "image_size": None, **extra}))


def test_convert_colmap_to_scannet_reads_back_equal(layouts, tmp_path):
    src = layouts["colmap"][0]
    main([str(src), str(tmp_path / "out"), "--from", "colmap"])
    a = _read("colmap", src)
    b = _read("scannet", tmp_path / "out", pixel_centre="integer", lower_res_maps=True)
    np.testing.assert_allclose(b.c2w.numpy(), a.c2w.numpy(), atol=1e-6)
    np.testing.assert_allclose(b.K.numpy(), a.K.numpy(), atol=1e-6)
    for key in ("images", "depths", "pseudo_semantic", "pseudo_instance"):
        np.testing.assert_array_equal(getattr(b, key).numpy(), getattr(a, key).numpy())
    assert b.train_ids == a.train_ids and b.test_ids == a.test_ids
    ga = a.load_ground_truth(list(a.test_ids))  # through each layout's own reader
    gb = b.load_ground_truth(list(b.test_ids))
    for x, y in zip(ga, gb):
        np.testing.assert_array_equal(x.numpy(), y.numpy())
    # the file holds ScanNet's convention: principal point half a pixel below psplat's
    K_file = np.loadtxt(tmp_path / "out" / "intrinsic" / "intrinsic_color.txt")
    np.testing.assert_allclose(K_file[:2, 2], a.K[0, :2, 2].double().numpy() - 0.5, atol=1e-6)


def test_convert_without_depth_writes_no_depth_folder(layouts, tmp_path):
    main([str(layouts["scannetpp_dslr"][0]), str(tmp_path / "out"), "--from", "scannetpp", "--sensor", "dslr"])
    assert not (tmp_path / "out" / "depth").exists()
    assert (tmp_path / "out" / "pose").is_dir() and (tmp_path / "out" / "classes.json").is_file()
