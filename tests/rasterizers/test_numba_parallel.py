"""The compiled kernels split over threads: the same results for any split, the fragments'
alpha, and the OpenMP wait policy psplat chooses at import (psplat/__init__.py).

The kernels take the number of parts (threads) as an argument, so 1 vs 3 parts is tested
on any machine: interleaved rows, per-part buffers and their reduction (blend_backward)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import psplat
from psplat.rasterizers import numba_ewa
from psplat.rasterizers.torch_3dgs import (ALPHA_MAX, TorchRasterizer, _pack_params,
                                          build_fragments, fragment_alpha)
from psplat.rasterizers.fragments import pixel_centres
from tests.rasterizers.scenes import random_scene
from tests.rasterizers.test_torch_3dgs import _camera

pytestmark = pytest.mark.skipif(not numba_ewa.available(), reason="numba not installed")


def _listed(dtype=torch.float32, seed=3):
    scene = [t.to(dtype) for t in random_scene(seed, 400, 5, spread=(0.6, 0.5, 0.8),
                                               scale=(0.05, 0.3), opacity=(0.2, 1.0))]
    cam = _camera(48, 40, dtype=dtype)
    with torch.no_grad():
        proj = TorchRasterizer(kernel="torch").project(*scene[:4], cam)
        frags = build_fragments(proj, 1 << 20, "numba")
    return scene, cam, proj, frags


def test_the_builders_alpha_is_the_blends_and_the_torch_paths():
    _, cam, proj, frags = _listed()
    params = _pack_params(proj)
    prm, crow, gid = (numba_ewa._np(t) for t in (params, frags.crow, frags.gid))
    recomputed = numba_ewa._fragment_alpha(prm, crow, gid, cam.width, ALPHA_MAX)
    assert frags.alpha is not None and frags.count > 1000
    # The same float32 formula compiled in two functions: bitwise equal where they compile
    # alike, but a fresh environment's compile differed by up to 6e-8 (1e-6 relative on small
    # alphas, 3 % of the fragments; LLVM contracts and vectorises the two loops differently).
    np.testing.assert_allclose(frags.alpha.numpy(), recomputed, rtol=2e-6, atol=1e-7)
    pixel = torch.repeat_interleave(torch.arange(cam.width * cam.height), frags.crow.diff())
    px, py = pixel_centres(pixel, cam.width, params.dtype)
    ref, _ = fragment_alpha(params, frags.gid, px, py)
    torch.testing.assert_close(frags.alpha, ref, atol=1e-6, rtol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_any_split_over_threads_gives_the_same_results(dtype):
    scene, cam, proj, frags = _listed(dtype)
    k = numba_ewa._kernels()
    params = _pack_params(proj).detach()
    prm, crow, gid, alpha = (numba_ewa._np(t) for t in (params, frags.crow, frags.gid,
                                                        frags.alpha))
    xs, ys = numba_ewa._centres(cam.width, cam.height, prm.dtype)
    feats = numba_ewa._np(scene[4][proj.ids])
    depths = numba_ewa._np(proj.depths)
    # the fragment list: rebuilt with 3 parts, bit for bit
    from psplat.rasterizers.torch_3dgs import _candidate_limit, _pixel_boxes
    from psplat.rasterizers.sparse_ops import depth_ranks
    boxes, lim2 = _pixel_boxes(params, cam.width, cam.height)
    consts = np.array([0.5, 9.0, 1 / 255, ALPHA_MAX, 2.0, 0.0], dtype=prm.dtype)
    args = (prm, numba_ewa._np(depth_ranks(proj.depths)[1]),
            *(numba_ewa._np(b) for b in (boxes.x0, boxes.y0, boxes.bw, boxes.bh)),
            numba_ewa._np(_candidate_limit(lim2)), consts, np.log(1e-4), xs, ys)
    for part in (1, 3):
        c3, g3, a3 = k[0](*args, part)
        assert np.array_equal(c3, crow) and np.array_equal(g3, gid) and np.array_equal(a3, alpha)
    # the direct render (its per-part row buffer): per row, so identical for any split
    direct = [k[3](*args[:8], 1e-4, *args[9:], feats, depths, part) for part in (1, 3)]
    assert direct[0][0].dtype == feats.dtype and np.abs(direct[0][0]).max() > 0
    for a, b in zip(*direct):
        assert np.array_equal(a, b)
    # forward blend and alpha: per pixel, so identical for any split
    one, three = k[1](crow, gid, alpha, feats, depths, cam.width, 1), \
        k[1](crow, gid, alpha, feats, depths, cam.width, 3)
    for a, b in zip(one, three):
        assert np.array_equal(a, b)
    # backward: per-part buffers summed, so equal up to the order of the sum
    gen = np.random.default_rng(0)
    n_pix = cam.width * cam.height
    g = (gen.standard_normal((n_pix, feats.shape[1])).astype(feats.dtype),
         gen.standard_normal(n_pix), gen.standard_normal(n_pix))
    max_len = int(np.diff(crow).max())
    res = [k[2](prm, crow, gid, alpha, xs, ys, feats, depths, prm.dtype.type(ALPHA_MAX), *g,
                part, max_len) for part in (1, 3)]
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    for a, b in zip(*res):
        assert np.abs(a).max() > 0
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol * np.abs(a).max())


def test_kernels_follow_torchs_thread_count(monkeypatch):
    import numba

    from psplat.rasterizers.numba_ewa import _threads

    monkeypatch.delenv("PSPLAT_NUMBA_THREADS", raising=False)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        pool = numba.config.NUMBA_NUM_THREADS
        assert _threads(100) == min(2, pool) == numba.get_num_threads()  # no cap
        assert _threads(1) == 1  # at most one thread per item
        monkeypatch.setenv("PSPLAT_NUMBA_THREADS", "1")  # the knob still caps
        assert _threads(100) == 1 == numba.get_num_threads()
    finally:
        torch.set_num_threads(before)


_FIRST_TOUCH = """
import numba, torch
from psplat.rasterizers import numba_ewa
numba_ewa._threads(4)  # numba's pool starts here, before any kernel is loaded
numba_ewa._kernels()
torch.randn(64, 64) @ torch.randn(64, 64)
maps = {line.split()[-1] for line in open("/proc/self/maps") if "libgomp" in line}
print(numba.threading_layer(), len(maps))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="needs /proc (Linux)")
def test_one_openmp_runtime_whatever_numba_call_comes_first():
    # numba fixes its threading layer when its pool starts; numba.set_num_threads (in
    # _threads) starts it.  Before issue 33 a process calling _threads first got "omp", i.e.
    # the system libgomp next to torch's own: two OpenMP runtimes in one process.
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    out = subprocess.run([sys.executable, "-c", _FIRST_TOUCH], env=env, check=True,
                         capture_output=True, text=True,
                         cwd=str(Path(__file__).resolve().parents[2])).stdout.split()
    assert out == [numba_ewa.LAYER, "1"]


def test_two_threads_render_and_gradients_as_one(monkeypatch):
    monkeypatch.delenv("PSPLAT_NUMBA_THREADS", raising=False)
    scene, cam, _, _ = _listed()
    outs = []
    for threads in (1, 2):
        before = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            leaves = [t.clone().requires_grad_(True) for t in scene]
            rast = TorchRasterizer(kernel="numba")
            proj = rast.project(*leaves[:4], cam)
            out = rast.render(proj, leaves[4].index_select(0, proj.ids))
            (out.channels.square().sum() + out.depth.sum() + out.alpha.sum()).backward()
            outs.append([out.channels.detach(), out.alpha.detach()] + [t.grad for t in leaves])
        finally:
            torch.set_num_threads(before)
    for a, b in zip(*outs):  # float32 sums in another order: relative to the largest entry
        # (both are ~5e-7 from the float64 gradients here, as the torch path's float32)
        assert float((a - b).abs().max()) <= 1e-5 * float(b.abs().max())


@pytest.mark.parametrize("load, expect", [(8.0, ("PASSIVE", None)), (0.1, (None, "30000"))])
def test_openmp_wait_policy_follows_the_load(monkeypatch, load, expect):
    for key in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT"):
        monkeypatch.setenv(key, "x")  # recorded, so teardown restores what was there
        monkeypatch.delenv(key)
    monkeypatch.setattr(psplat.os, "getloadavg", lambda: (load, load, load))
    monkeypatch.setattr(psplat.os, "cpu_count", lambda: 2)
    psplat._openmp_wait_policy()
    assert (psplat.os.environ.get("OMP_WAIT_POLICY"), psplat.os.environ.get("GOMP_SPINCOUNT")) \
        == expect


def test_openmp_wait_policy_leaves_an_explicit_setting(monkeypatch):
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    monkeypatch.setenv("GOMP_SPINCOUNT", "x")
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setattr(psplat.os, "getloadavg", lambda: (8.0, 8.0, 8.0))
    psplat._openmp_wait_policy()
    assert psplat.os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
    assert "GOMP_SPINCOUNT" not in psplat.os.environ


def test_openmp_wait_policy_without_a_load_average(monkeypatch):
    for key in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT"):
        monkeypatch.setenv(key, "x")
        monkeypatch.delenv(key)
    monkeypatch.delattr(psplat.os, "getloadavg")  # as on Windows
    psplat._openmp_wait_policy()
    assert psplat.os.environ.get("GOMP_SPINCOUNT") == "30000"


@pytest.mark.skipif(os.environ.get("NUMBA_BOUNDSCHECK") != "1",
                    reason="only under NUMBA_BOUNDSCHECK=1 (.ci/run's checked pass)")
def test_the_checked_pass_really_checks_indices():
    # The kernels are cache=True: a build cached without the checks would run unchecked and
    # the pass would prove nothing.  A box reaching past the image's last row must raise in
    # the (sequential) row binning.  numba 0.68 checks no index inside a prange body, so the
    # parallel loops are audited in Python instead (test_numba_audit.py).
    from psplat.rasterizers import _numba_ewa_kernels as k

    numba_ewa._kernels()
    one = np.zeros(1, dtype=np.int64)
    with pytest.raises(IndexError):
        k._rows_of_boxes(one, one + 3, one + 1, one + 2, 4)  # rows 3, 4 of an image of 4
