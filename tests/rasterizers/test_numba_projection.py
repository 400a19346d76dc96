"""The compiled EWA projection (numba_ewa.EWAProject) against the tensor-op projection of
torch_3dgs (the reference): the same visible set and radii, values and gradients to 1e-6 in
float64 on scenes with Gaussians behind the camera, off-screen and with a clamped Jacobian;
float64 gradcheck of the hand-written backward; float32 no worse than the reference."""

import pytest
import torch

from psplat.core.cameras import Camera
from psplat.rasterizers import numba_ewa
from psplat.rasterizers.torch_3dgs import TorchRasterizer, ewa_project

from .scenes import F64, look_viewmat, random_scene

pytestmark = pytest.mark.skipif(not numba_ewa.available(), reason="numba not installed")


def _camera(dtype=F64, w=64, h=48) -> Camera:
    K = torch.tensor([[55.0, 0, 31.0], [0, 52.0, 25.0], [0, 0, 1]], dtype=dtype)
    return Camera(look_viewmat(0.4, -0.25, (0.2, -0.1, -0.4)).to(dtype), K, w, h)


def _scene(seed: int, n: int = 600, dtype=F64):
    """Spread wide around the camera: some behind it, many off-screen, big ones near the
    edges (visible with their centre beyond the Jacobian's clamp)."""
    means, quats, scales, opac, _ = random_scene(seed, n, 1, centre=(0.0, 0.0, 1.5),
                                                 spread=(2.5, 2.0, 2.0), scale=(0.02, 0.6))
    return [t.to(dtype) for t in (means, quats, scales, opac)]


def _project(kind: str, leaves, cam):
    return TorchRasterizer(kernel="numba", projection=kind).project(*leaves, cam)


def _loss(proj) -> torch.Tensor:
    g = torch.Generator().manual_seed(5)
    w = [torch.randn(t.shape, generator=g, dtype=t.dtype) for t in
         (proj.means2d, proj.conics, proj.depths, proj.opacities)]
    return ((proj.means2d * w[0]).sum() + (proj.conics.sin() * w[1]).sum()
            + (proj.depths.square() * w[2]).sum() + (proj.opacities * w[3]).sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_values_and_gradients_match_the_torch_projection_float64(seed):
    cam = _camera()
    scene = _scene(seed)
    out = {}
    for kind in ("torch", "numba"):
        leaves = [t.clone().requires_grad_(True) for t in scene]
        proj = _project(kind, leaves, cam)
        _loss(proj).backward()
        out[kind] = proj, [t.grad for t in leaves]
    (ref, ref_g), (got, got_g) = out["torch"], out["numba"]
    assert torch.equal(got.ids, ref.ids) and torch.equal(got.radii, ref.radii)
    assert got.radii.dtype == torch.int32 and got.ids.dtype == torch.long
    for f in ("means2d", "conics", "depths", "opacities"):
        torch.testing.assert_close(getattr(got, f), getattr(ref, f), rtol=1e-6, atol=1e-9)
    for g, g_ref in zip(got_g, ref_g):
        torch.testing.assert_close(g, g_ref, rtol=1e-6, atol=1e-6 * float(g_ref.abs().max()))
    # the scene exercises every branch: culled behind / off-screen, kept with a clamped J
    depths = (scene[0] @ cam.viewmat[:3, :3].T + cam.viewmat[:3, 3])[:, 2]
    assert (depths < 0).sum() > 20
    m2d, _, _ = ewa_project(*scene[:3], cam)
    off = (m2d[:, 0] < 0) | (m2d[:, 0] > cam.width) | (m2d[:, 1] < 0) | (m2d[:, 1] > cam.height)
    off_kept = off[ref.ids] & (depths[ref.ids] > 0)
    assert 0 < ref.num_visible < scene[0].shape[0] and off_kept.sum() > 5
    x_over_z = ((scene[0] @ cam.viewmat[:3, :3].T + cam.viewmat[:3, 3])[:, 0] / depths)[ref.ids]
    assert (x_over_z.abs() > 1.3 * cam.width / 2 / 55.0).any()  # beyond the FoV clamp


def test_compiled_backward_gradcheck_float64():
    cam = _camera()
    means, quats, scales, _ = _scene(3, n=40)
    means = means * 0.4 + torch.tensor([0.3, 0.0, 1.0], dtype=F64)  # mostly in view
    consts = numba_ewa.projection_constants(cam, cam.near, cam.far, 0.3, 0.3)
    ids = numba_ewa.EWAProject.apply(means, quats, scales, cam.viewmat, consts)[0]
    assert len(ids) > 10
    leaves = [t.clone().requires_grad_(True) for t in (means, quats, scales)]

    def f(m, q, s):
        _, m2d, con, z, _ = numba_ewa.EWAProject.apply(m, q, s, cam.viewmat, consts)
        return m2d, con, z

    # a perturbation of 1e-6 must not change the visible set (checked: ids stable)
    assert torch.autograd.gradcheck(f, leaves, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_float32_is_as_accurate_as_the_torch_projection():
    """float32 inputs: both paths against the float64 projection; the compiled one (float64
    inside) may not be worse than the tensor-op reference."""
    cam64 = _camera()
    scene64 = _scene(4)
    truth = _project("torch", scene64, cam64)
    cam32 = _camera(torch.float32)
    scene32 = [t.float() for t in scene64]
    errs = {}
    for kind in ("torch", "numba"):
        p = _project(kind, scene32, cam32)
        assert torch.equal(p.ids, truth.ids)
        assert p.means2d.dtype == torch.float32
        errs[kind] = max(float(((getattr(p, f).double() - getattr(truth, f)).abs()
                                / (getattr(truth, f).abs() + 1)).max())
                         for f in ("means2d", "conics", "depths"))
    assert errs["numba"] <= errs["torch"] + 1e-7, errs


def test_kernel_and_projection_options():
    assert TorchRasterizer(kernel="numba").projection == "numba"
    assert TorchRasterizer(kernel="torch").projection == "torch"
    assert TorchRasterizer(kernel="numba", projection="torch").projection == "torch"
    with pytest.raises(ValueError, match="kernel must be one of"):
        TorchRasterizer(projection="cuda")
    cam = _camera()
    leaves = [t.clone().requires_grad_(True) for t in _scene(0, n=50)]
    assert type(_project("numba", leaves, cam).means2d.grad_fn).__name__ == "EWAProjectBackward"
    assert type(_project("torch", leaves, cam).means2d.grad_fn).__name__ != "EWAProjectBackward"
    with torch.no_grad():  # no graph, same values
        a, b = _project("numba", leaves, cam), _project("torch", leaves, cam)
    assert a.means2d.grad_fn is None
    torch.testing.assert_close(a.conics, b.conics, rtol=1e-9, atol=1e-12)
