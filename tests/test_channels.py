"""Channel packing: rgb | the base's channels | each head's, blended in one pass and routed back."""

import pytest
import torch

from psplat.core.channels import pack, unpack
from psplat.rasterizers.types import RenderOutput


def test_pack_unpack_round_trip_and_background_only_on_rgb():
    rgb, normals, sem = torch.rand(6, 3), torch.rand(6, 3), torch.rand(6, 5)
    channels, bg, layout = pack([("rgb", rgb), ("normals", normals), ("semantic", sem)],
                                torch.tensor([0.1, 0.2, 0.3]))
    assert channels.shape == (6, 11) and layout.names == ("rgb", "normals", "semantic")
    assert bg.tolist() == pytest.approx([0.1, 0.2, 0.3] + [0.0] * 8)
    out = unpack(channels[None], layout)  # [1, 6, 11] as an "image"
    for name, g in (("rgb", rgb), ("normals", normals), ("semantic", sem)):
        assert torch.equal(out[name][0], g)
    with pytest.raises(ValueError, match="start with"):
        pack([("normals", normals)], torch.zeros(3))
    with pytest.raises(ValueError, match="unique"):
        pack([("rgb", rgb), ("rgb", rgb)], torch.zeros(3))


class _MeanRasterizer:
    """Stub: 'blends' by averaging the visible Gaussians' channels into a 2x2 image."""

    primitives = frozenset({"3dgs"})

    def project(self, means, quats, scales, opacities, camera):
        from psplat.rasterizers.types import Projection

        n = means.shape[0]
        return Projection(ids=torch.arange(1, n), means2d=torch.zeros(n - 1, 2),
                          depths=torch.ones(n - 1), radii=torch.ones(n - 1, 2, dtype=torch.int32),
                          opacities=opacities[1:], camera=camera)

    def render(self, proj, channels, background=None):
        self.background = background
        img = channels.mean(0).expand(2, 2, -1)
        return RenderOutput(channels=img, depth=torch.ones(2, 2), alpha=torch.ones(2, 2))


def test_module_render_routes_base_and_head_channels():
    """A surfel base's normal channels and a head's channels come back under their own names."""
    from psplat.bases.surfel import GaussianSurfel
    from psplat.heads.base import Head
    from psplat.model.module import PanopticSplatting

    class TwoChannelHead(Head):
        key = "toy"

        def gaussian_channels(self, params, geom, ids):
            return torch.stack([ids.float(), -ids.float()], -1)

        def decode(self, blended):
            return {"toy_map": blended}

    torch.manual_seed(0)
    base = GaussianSurfel(thickness=1e-3, normal_knn=3)
    module = PanopticSplatting(base, _MeanRasterizer(), heads={"toy": TwoChannelHead()},
                               background=(0.5, 0.5, 0.5))
    pts = torch.rand(12, 3)
    module.init_gaussians(pts, torch.rand(12, 3), 1.0)
    view = {"image": torch.zeros(2, 2, 3), "c2w": torch.eye(4), "K": torch.eye(3)}
    maps = module.render(view)
    geom = base.activate(module.params)
    proj = module.rasterizer.project(geom.means, geom.quats, geom.scales, geom.opacities, module.camera_of(view))
    extra = base.extra_channels(geom, proj)
    assert set(extra) <= set(maps)  # the base's own channels (surfel normals) are maps
    for key, g in extra.items():
        assert torch.allclose(maps[key][0, 0], g.mean(0))
    assert torch.allclose(maps["rgb"][0, 0], geom.colors[1:].mean(0))
    ids = torch.arange(1, 12).float()
    assert torch.allclose(maps["toy_map"][0, 0], torch.stack([ids.mean(), -ids.mean()]))
    width = 3 + sum(g.shape[-1] for g in extra.values()) + 2
    bg = module.rasterizer.background
    assert bg.shape == (width,) and bg[:3].tolist() == [0.5] * 3 and not bg[3:].any()
