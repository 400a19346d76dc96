import torch
from torchmetrics.functional.image import structural_similarity_index_measure as tm_ssim

from psplat.losses.photometric import psnr, rgb_loss, ssim


def test_ssim_matches_torchmetrics():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(1, 3, 40, 50, generator=g, dtype=torch.float64)
    b = (a + 0.1 * torch.randn(1, 3, 40, 50, generator=g, dtype=torch.float64)).clamp(0, 1)
    ours = ssim(a, b)
    ref = tm_ssim(a, b, data_range=1.0)
    assert torch.allclose(ours, ref, atol=1e-6), (ours, ref)
    assert torch.allclose(ssim(a, a), torch.tensor(1.0, dtype=torch.float64))


def test_rgb_loss_and_psnr():
    a = torch.full((8, 8, 3), 0.5)
    b = a + 0.1
    terms = rgb_loss(a, b, ssim_lambda=0.0)
    assert torch.allclose(terms["rgb"], torch.tensor(0.1))
    # MSE = 0.01 -> 20 dB
    assert torch.allclose(psnr(a, b), torch.tensor(20.0), atol=1e-4)
