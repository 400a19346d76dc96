"""Label warping loss against hand-built references (analytic plane renders, pixel shifts)."""

import math

import pytest
import torch

from psplat.losses.warp import neighbour_frames, warp_loss

PLANE_Z = 2.0


def _K(fx: float, fy: float, cx: float, cy: float) -> torch.Tensor:
    return torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)


def _pose(tx=0.0, ty=0.0, tz=0.0, yaw_deg=0.0) -> torch.Tensor:
    """c2w [4, 4]: rotation about the camera y axis by yaw, then translation."""
    a = math.radians(yaw_deg)
    c2w = torch.eye(4, dtype=torch.float64)
    c2w[:3, :3] = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0],
                                [-math.sin(a), 0, math.cos(a)]], dtype=torch.float64)
    c2w[:3, 3] = torch.tensor([tx, ty, tz], dtype=torch.float64)
    return c2w


def _label_field(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Smooth 3-class distribution [..., 3] defined on world (x, y) of the plane."""
    logits = torch.stack([torch.sin(2 * x), torch.cos(2 * x + y), 0.5 * y], dim=-1)
    return logits.softmax(dim=-1)


def _render_plane(c2w, K, h, w):
    """Analytic render of the plane world z = PLANE_Z: (sem [H, W, 3], depth [H, W]).

    Independent of the loss code path: rays are built per pixel centre and intersected with
    the plane in world coordinates.
    """
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64) + 0.5,
                          torch.arange(w, dtype=torch.float64) + 0.5, indexing="ij")
    d_cam = torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], torch.ones_like(u)], -1)
    d_world = d_cam @ c2w[:3, :3].T
    t = (PLANE_Z - c2w[2, 3]) / d_world[..., 2]  # camera z of the hit, since d_cam.z = 1
    hit = c2w[:3, 3] + t[..., None] * d_world
    return _label_field(hit[..., 0], hit[..., 1]).float(), t.float()


def _ramp(h, w, slopes, shift=0.0):
    """sem[i, j, c] = slopes[c] * (j + 0.5 + shift): linear in u, so bilinear sampling is exact."""
    u = torch.arange(w, dtype=torch.float64) + 0.5 + shift
    return (u[None, :, None] * torch.tensor(slopes, dtype=torch.float64)).expand(h, w, -1).float()


def test_same_plane_seen_by_two_cameras_gives_near_zero_loss():
    h, w = 32, 48
    K_m, c2w_m = _K(40, 40, 24, 16), _pose()
    # Neighbour: other resolution and intrinsics, translated and slightly rotated.
    hn, wn = 24, 40
    K_n, c2w_n = _K(30, 31, 20.5, 11.5), _pose(0.1, -0.05, 0.1, yaw_deg=3.0)
    sem_m, depth_m = _render_plane(c2w_m, K_m, h, w)
    sem_n, _ = _render_plane(c2w_n, K_n, hn, wn)
    loss, info = warp_loss(sem_m, depth_m, K_m, c2w_m, sem_n, K_n, c2w_n)
    assert 0.5 < info["valid_fraction"] < 1.0
    assert loss.item() < 3e-3, loss
    # The geometry matters: a wrong neighbour pose gives a clearly larger loss.
    wrong, _ = warp_loss(sem_m, depth_m, K_m, c2w_m, sem_n, K_n, _pose(-0.2, 0.1))
    assert wrong.item() > 20 * loss.item()


def test_integer_shift_identity_pose_gives_hand_computed_loss():
    h, w, slopes = 6, 9, [0.1, -0.03, 0.02]
    sem_m, sem_n = _ramp(h, w, slopes), _ramp(h, w, slopes, shift=1.0)
    depth, K, eye = torch.full((h, w), 2.0), _K(8, 8, 4.5, 3), _pose()
    l1, info = warp_loss(sem_m, depth, K, eye, sem_n, K, eye)
    l2, _ = warp_loss(sem_m, depth, K, eye, sem_n, K, eye, distance="l2")
    assert info["valid_fraction"] == 1.0
    assert l1.item() == pytest.approx(sum(abs(s) for s in slopes), rel=1e-5)
    assert l2.item() == pytest.approx(math.sqrt(sum(s * s for s in slopes)), rel=1e-5)


def test_half_pixel_shift_through_pose():
    # Moving n by tx shifts every point by fx * tx / z pixels to the left in n's image.
    h, w, fx, z, slopes = 5, 10, 10.0, 2.0, [0.2, -0.1]
    tx = 0.5 * z / fx
    sem = _ramp(h, w, slopes)
    depth, K = torch.full((h, w), z), _K(fx, fx, 5, 2.5)
    loss, info = warp_loss(sem, depth, K, _pose(), sem, K, _pose(tx=tx))
    # Column 0 lands on u = 0 (the image edge, still inside) and reads the border pixel, which
    # equals its own value; every other column reads the ramp half a pixel earlier.
    expected = 0.5 * sum(abs(s) for s in slopes) * (w - 1) / w
    assert info["valid_fraction"] == 1.0
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_pixel_centre_convention_identity_is_exact():
    g = torch.Generator().manual_seed(0)
    h, w, c = 7, 11, 5  # non-square catches swapped axes
    sem = torch.rand(h, w, c, generator=g)
    depth = 0.5 + 3 * torch.rand(h, w, generator=g)
    K, eye = _K(9.0, 7.0, 5.2, 3.9), _pose()
    loss, info = warp_loss(sem, depth, K, eye, sem, K, eye)
    assert info["valid_fraction"] == 1.0
    assert loss.item() < 1e-6


def test_out_of_bounds_pixels_contribute_nothing():
    g = torch.Generator().manual_seed(1)
    h, w, fx, z = 8, 32, 16.0, 2.0
    K = _K(fx, fx, 16, 4)
    c2w_n = _pose(tx=(w / 2) * z / fx)  # shifts by exactly W/2 pixels
    sem_m, sem_n = torch.rand(h, w, 3, generator=g), torch.rand(h, w, 3, generator=g)
    sem_m[:, : w // 2] = 1e6  # these pixels land left of n's image: must be ignored
    loss, info = warp_loss(sem_m, torch.full((h, w), z), K, _pose(), sem_n, K, c2w_n)
    assert info["valid_fraction"] == pytest.approx(0.5)
    assert info["valid"][:, w // 2:].all() and not info["valid"][:, : w // 2].any()
    ref = (sem_m[:, w // 2:] - sem_n[:, : w // 2]).abs().sum(-1).mean()
    assert loss.item() == pytest.approx(ref.item(), rel=1e-5)


def test_behind_camera_and_invalid_inputs_give_differentiable_zero():
    h, w = 6, 8
    K = _K(8, 8, 4, 3)
    sem_m = torch.rand(h, w, 3, requires_grad=True)
    sem_n = torch.rand(h, w, 3, requires_grad=True)
    depth = torch.full((h, w), 2.0)
    cases = [
        dict(c2w_n=_pose(tz=4.0)),  # plane is behind n (z = -2); projections would be in-image
        dict(c2w_n=_pose(), depth_m=torch.zeros(h, w)),
        dict(c2w_n=_pose(), valid_m=torch.zeros(h, w, dtype=torch.bool)),
    ]
    for case in cases:
        d = case.get("depth_m", depth)
        loss, info = warp_loss(sem_m, d, K, _pose(), sem_n, K, case["c2w_n"],
                               valid_m=case.get("valid_m"))
        assert info["valid_fraction"] == 0.0 and not info["valid"].any()
        assert loss.item() == 0.0 and loss.requires_grad
        loss.backward()
        assert torch.equal(sem_m.grad, torch.zeros_like(sem_m))


def test_valid_m_masks_pixels():
    h, w = 4, 6
    K, eye = _K(6, 6, 3, 2), _pose()
    sem_m, sem_n = torch.zeros(h, w, 2), torch.zeros(h, w, 2)
    sem_m[0] = 5.0  # disagreement only in row 0, which valid_m removes
    valid_m = torch.ones(h, w, dtype=torch.bool)
    valid_m[0] = False
    loss, info = warp_loss(sem_m, torch.ones(h, w), K, eye, sem_n, K, eye, valid_m=valid_m)
    assert loss.item() == 0.0 and info["valid_fraction"] == pytest.approx(0.75)


def test_occlusion_switch():
    g = torch.Generator().manual_seed(2)
    h, w = 10, 12
    K, eye = _K(10, 10, 6, 5), _pose()
    sem_m = torch.rand(h, w, 4, generator=g)
    sem_n = sem_m.clone()
    depth_m = torch.full((h, w), 2.0)
    depth_n = torch.full((h, w), 2.0 * 1.04)  # within the 5 % tolerance: kept
    depth_n[2:6, 3:8] = 1.0  # occluder in front of m's surface as seen from n
    sem_n[2:6, 3:8] = torch.rand(4, 5, 4, generator=g)  # n sees the occluder's labels there
    occluded = torch.zeros(h, w, dtype=torch.bool)
    occluded[2:6, 3:8] = True

    on, info_on = warp_loss(sem_m, depth_m, K, eye, sem_n, K, eye, depth_n=depth_n)
    assert torch.equal(info_on["valid"], ~occluded)
    assert on.item() < 1e-6

    ref = (sem_m - sem_n).abs().sum(-1).mean()
    for off_kwargs in (dict(depth_n=depth_n, occlusion_tol=None), dict()):
        off, info_off = warp_loss(sem_m, depth_m, K, eye, sem_n, K, eye, **off_kwargs)
        assert info_off["valid"].all()
        assert off.item() == pytest.approx(ref.item(), rel=1e-5)


def test_gradients_reach_both_semantic_maps_not_depth():
    g = torch.Generator().manual_seed(3)
    h, w = 8, 10
    K = _K(10, 10, 5, 4)
    sem_m = torch.rand(h, w, 3, generator=g, requires_grad=True)
    sem_n = torch.rand(h, w, 3, generator=g, requires_grad=True)
    depth = torch.full((h, w), 2.0, requires_grad=True)
    for distance in ("l1", "l2"):
        sem_m.grad = sem_n.grad = None
        loss, _ = warp_loss(sem_m, depth, K, _pose(), sem_n, K, _pose(tx=0.13), distance=distance)
        loss.backward()
        for t in (sem_m, sem_n):
            assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0
        assert depth.grad is None
    # l2 on identical maps: zero differences must not produce NaN gradients.
    same = sem_m.detach().clone().requires_grad_(True)
    loss, _ = warp_loss(same, depth, K, _pose(), same, K, _pose(), distance="l2")
    loss.backward()
    assert torch.isfinite(same.grad).all()


def test_rejects_bad_arguments():
    K, eye, d = _K(4, 4, 2, 2), _pose(), torch.ones(4, 4)
    with pytest.raises(ValueError):
        warp_loss(torch.rand(4, 4, 3), d, K, eye, torch.rand(4, 4, 3), K, eye, distance="kl")
    with pytest.raises(ValueError):
        warp_loss(torch.rand(4, 4, 3), d, K, eye, torch.rand(4, 4, 2), K, eye)


def test_neighbour_frames():
    ids = [10, 20, 30, 40]
    assert neighbour_frames(ids, 1, [-1, 1]) == [10, 30]
    assert neighbour_frames(ids, 0, [-1, 1]) == [20]
    assert neighbour_frames(ids, 3, [-1, 1]) == [30]
    assert neighbour_frames(ids, 1, [-2, -1, 1, 2]) == [10, 30, 40]
    assert neighbour_frames(ids, 2, []) == []
    assert neighbour_frames([7], 0, [-1, 1]) == []
    with pytest.raises(IndexError):
        neighbour_frames(ids, 4, [-1])
    with pytest.raises(IndexError):
        neighbour_frames(ids, -1, [1])
