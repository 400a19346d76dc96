"""Exported PLYs as third-party readers see them: plyfile reads the standard 3DGS layout back
with every SH band and the label properties; the values match gsplat's own PLY exporter
(an independent writer of the same layout); a trained run's point_cloud.ply and per-object
PLYs carry SH and the same object ids as psplat.predict.objects."""

import numpy as np
import pytest
import torch

from psplat.core.ply import REQUIRED_PROPERTIES, SH_C0, read_gaussian_ply, sh_rest_of, write_gaussian_ply

plyfile = pytest.importorskip("plyfile", reason="the dev extra's plyfile (pip install 'psplat[dev]')")

# The property set SuperSplat and the 3DGS (SIBR) viewer read, in the original save_ply order.
def standard_names(degree: int) -> list[str]:
    rest = 3 * ((degree + 1) ** 2 - 1)
    return (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
            + [f"f_rest_{i}" for i in range(rest)]
            + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])


def _gaussians(n: int, degree: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    k = (degree + 1) ** 2
    quats = torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=-1)
    return dict(means=torch.randn(n, 3, generator=g), scales=torch.rand(n, 3, generator=g) * 0.1 + 0.01,
                quats=quats, opacities=torch.rand(n, generator=g) * 0.9 + 0.05,
                colors=torch.rand(n, 3, generator=g), sh_rest=torch.randn(n, k - 1, 3, generator=g) * 0.1)


def _vertex(path):
    data = plyfile.PlyData.read(str(path))
    return data["vertex"]


@pytest.mark.parametrize("degree", [0, 1, 3])
def test_plyfile_reads_all_sh_bands_and_labels(tmp_path, degree):
    g = _gaussians(50, degree)
    cls = torch.arange(50) % 7
    inst = torch.arange(50) // 5
    write_gaussian_ply(tmp_path / "s.ply", g["means"], g["scales"], g["quats"], g["opacities"], g["colors"],
                       extra={"class_id": cls, "instance_id": inst}, sh_rest=g["sh_rest"] if degree else None)
    v = _vertex(tmp_path / "s.ply")
    names = [p.name for p in v.properties]
    assert names == standard_names(degree) + ["class_id", "instance_id"]
    assert set(REQUIRED_PROPERTIES) <= set(names)
    assert v.count == 50
    # Stored as 3DGS does: log scale, logit opacity, SH DC, wxyz quaternion.
    np.testing.assert_allclose(np.stack([v[f"scale_{i}"] for i in range(3)], 1), g["scales"].log().numpy(), rtol=1e-5)
    np.testing.assert_allclose(v["opacity"], torch.logit(g["opacities"]).numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.stack([v[f"rot_{i}"] for i in range(4)], 1), g["quats"].numpy(), rtol=1e-6)
    rgb = 0.5 + SH_C0 * np.stack([v[f"f_dc_{i}"] for i in range(3)], 1)
    np.testing.assert_allclose(rgb, g["colors"].numpy(), atol=1e-6)
    # Channel-major f_rest, written out by hand: f_rest_{c*(K-1) + j} = coefficient j+1 of channel c.
    k1 = (degree + 1) ** 2 - 1
    for c in range(3):
        for j in range(k1):
            np.testing.assert_array_equal(v[f"f_rest_{c * k1 + j}"], g["sh_rest"][:, j, c].numpy())
    assert v["class_id"].dtype.kind == "i" and v["instance_id"].dtype.kind == "i"
    np.testing.assert_array_equal(v["class_id"], cls.numpy())
    np.testing.assert_array_equal(v["instance_id"], inst.numpy())
    # psplat's own reader agrees, and rebuilds gsplat's shN layout.
    back = read_gaussian_ply(tmp_path / "s.ply")
    np.testing.assert_array_equal(sh_rest_of(back), g["sh_rest"].numpy() if degree else np.zeros((50, 0, 3)))


def test_values_match_gsplats_ply_exporter(tmp_path):
    """gsplat's export_splats(format='ply') writes the same layout from raw parameters
    (sh0 [N,1,3], shN [N,K-1,3], log scales, logit opacities): every property it writes is
    equal to ours (it writes no normals and no labels)."""
    exporter = pytest.importorskip("gsplat.exporter")
    g = _gaussians(40, 3, seed=1)
    write_gaussian_ply(tmp_path / "ours.ply", g["means"], g["scales"], g["quats"], g["opacities"], g["colors"],
                       sh_rest=g["sh_rest"])
    sh0 = ((g["colors"] - 0.5) / SH_C0)[:, None]
    exporter.export_splats(g["means"], g["scales"].log(), g["quats"], torch.logit(g["opacities"]), sh0, g["sh_rest"],
                           format="ply", save_to=str(tmp_path / "gsplat.ply"))
    ours, theirs = _vertex(tmp_path / "ours.ply"), _vertex(tmp_path / "gsplat.ply")
    their_names = [p.name for p in theirs.properties]
    assert [n for n in standard_names(3) if n not in ("nx", "ny", "nz")] == their_names
    for name in their_names:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=1e-5, atol=1e-6, err_msg=name)


def test_an_empty_ply_is_valid(tmp_path):
    g = _gaussians(0, 3)
    write_gaussian_ply(tmp_path / "e.ply", g["means"], g["scales"], g["quats"], g["opacities"], g["colors"],
                       extra={"class_id": torch.zeros(0)}, sh_rest=g["sh_rest"])
    v = _vertex(tmp_path / "e.ply")
    assert v.count == 0 and [p.name for p in v.properties] == standard_names(3) + ["class_id"]


def test_a_label_may_not_shadow_a_standard_property(tmp_path):
    g = _gaussians(3, 0)
    with pytest.raises(ValueError, match="opacity"):
        write_gaussian_ply(tmp_path / "x.ply", g["means"], g["scales"], g["quats"], g["opacities"], g["colors"],
                           extra={"opacity": torch.zeros(3)})


@pytest.fixture(scope="module")
def sh_run(tmp_path_factory):
    """A tiny panoptic run with SH degree 3 (the real layouts' default)."""
    from psplat.tools.run_folder import load_run
    from tests.eval.tiny_run import train_tiny_run

    run, _ = train_tiny_run(tmp_path_factory.mktemp("ply_run"), "base.params.sh_degree=3")
    return run, load_run(run)


def test_run_point_cloud_has_sh_and_the_object_ids(sh_run):
    from psplat.predict.objects import gaussian_labels

    folder, run = sh_run
    v = _vertex(folder / "point_cloud.ply")
    names = [p.name for p in v.properties]
    assert names[:len(standard_names(3))] == standard_names(3)
    assert {"class_id", "instance_id", "semantic_class", "instance_query"} <= set(names)
    geom = run.module.base.activate(run.module.params)
    assert v.count == run.module.store.num_gaussians
    np.testing.assert_allclose(sh_rest_of({n: v[n] for n in names}), geom.sh_rest.detach().numpy(), atol=1e-6)
    labels = gaussian_labels(run.module, run.scene.classes.thing_ids, run.groups)
    np.testing.assert_array_equal(v["class_id"], labels.semantic.numpy())
    np.testing.assert_array_equal(v["instance_id"], labels.instance.numpy())


def test_object_plys_carry_sh_and_labels(sh_run, tmp_path):
    """Each object's file: its Gaussians (in store order) with their SH bands, their own class
    (class_id: the Gaussian's semantic class, as in point_cloud.ply; the object's voted class is
    objects.json's) and the object's id."""
    from psplat.predict.objects import gaussian_labels
    from psplat.tools.export_objects import export_objects

    _, run = sh_run
    entries = export_objects(run.module, run.scene.classes, tmp_path, run.groups)
    labels = gaussian_labels(run.module, run.scene.classes.thing_ids, run.groups)
    sh_rest = run.module.base.activate(run.module.params).sh_rest.detach()
    total = 0
    for e in entries:
        v = _vertex(tmp_path / e["file"])
        names = [p.name for p in v.properties]
        assert names == standard_names(3) + ["class_id", "instance_id"], e["file"]
        assert v.count == e["count"]
        total += v.count
        mask = labels.instance == e["id"]
        np.testing.assert_array_equal(v["instance_id"], labels.instance[mask].numpy())
        np.testing.assert_array_equal(v["class_id"], labels.semantic[mask].numpy())
        np.testing.assert_allclose(sh_rest_of({n: v[n] for n in names}), sh_rest[mask].numpy(), atol=1e-6)
    assert total == run.module.store.num_gaussians
