"""Every index the compiled kernels read or write, checked in their own source (issue 33).

NUMBA_BOUNDSCHECK=1 does not reach a prange body (numba 0.68: an out-of-range index in a
parallel loop neither raises nor is reported, while the same index in a plain njit function
raises; test_numba_parallel.py shows that the checked pass does check the helpers), and the
kernels' work is all in prange bodies.  So here each kernel's Python source (`py_func`) is
run as written, with numba.prange one iteration after another, on arrays that check

* every integer index: in range, never negative (numpy, like numba, would silently wrap a
  negative one; the source reads `[-1]` only as "the last");
* every element one prange iteration writes or reads against what *other* iterations of the
  same parallel loop wrote: two iterations touching one element is a race when they run on
  different threads (each iteration may), whatever the thread count.

The results are compared with the compiled kernels', so the audited run is the same
computation.  Tiny scenes: the audit runs in Python, every index through __getitem__.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
import torch

from psplat.rasterizers import numba_ewa

pytestmark = pytest.mark.skipif(not numba_ewa.available(), reason="numba not installed")


class Violation(AssertionError):
    pass


class _State:
    region = 0
    it = None  # the running prange iteration, None outside parallel loops


def _check_int_keys(key, shape, write: bool):
    keys = key if isinstance(key, tuple) else (key,)
    for axis, k in enumerate(keys):
        if isinstance(k, (int, np.integer)):
            if k < 0 and (write or k != -1):
                raise Violation(f"negative index {k} on axis {axis} (shape {shape})")
            if k >= shape[axis]:
                raise Violation(f"index {k} past axis {axis} of shape {shape}")


class Audited(np.ndarray):
    """An array whose element accesses are checked (see the module docstring).  Views share
    their root's ownership records, through `_pos` (each element's flat position there)."""

    def __array_finalize__(self, obj):
        # a new buffer (allocation, copy, ufunc result): its own records; views made by
        # __getitem__ are re-pointed at their root's just after
        self._pos = np.arange(self.size).reshape(self.shape)
        self._region = np.full(self.size, -1)
        self._iter = np.full(self.size, -1)

    def _touch(self, key, write: bool):
        _check_int_keys(key, self.shape, write)
        pos = np.asarray(self._pos[key]).ravel()
        if _State.it is not None and pos.size:
            same = self._region[pos] == _State.region
            other = same & (self._iter[pos] != _State.it)
            if other.any():
                raise Violation(f"prange iteration {_State.it} {'wrote' if write else 'read'}"
                                f" element {pos[other][0]} that iteration "
                                f"{self._iter[pos[other][0]]} wrote in the same loop")
            if write:
                self._region[pos] = _State.region
                self._iter[pos] = _State.it
        return pos

    def __repr__(self):  # numpy's printing indexes with negatives: show the plain array
        return "Audited" + repr(self.view(np.ndarray))

    def __getitem__(self, key):
        self._touch(key, write=False)
        out = super().__getitem__(key)
        if isinstance(out, Audited):
            out._pos, out._region, out._iter = self._pos[key], self._region, self._iter
        return out

    def __setitem__(self, key, value):
        self._touch(key, write=True)
        super().__setitem__(key, value)


def _audited(a: np.ndarray) -> Audited:
    out = np.array(a).view(Audited)
    out.__array_finalize__(None)
    out.setflags(write=False)  # a kernel never writes its inputs
    return out


def _prange(n):
    _State.region += 1
    try:
        for i in range(n):
            _State.it = i
            yield i
    finally:
        _State.it = None


def _np_shim():
    shim = types.SimpleNamespace(**{k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
    for name in ("empty", "zeros", "ones"):
        real = getattr(np, name)
        setattr(shim, name, lambda *a, _real=real, **kw: _real(*a, **kw).view(Audited))
    shim.cumsum = lambda a, *r, **kw: np.cumsum(np.asarray(a), *r, **kw).view(Audited)
    return shim


def _python_kernels(module):
    """module's njit functions as plain Python over the shims (helpers too)."""
    import numba

    g = dict(vars(module))
    g["np"] = _np_shim()
    g["numba"] = types.SimpleNamespace(prange=_prange)
    for name, obj in vars(module).items():
        if isinstance(obj, numba.core.registry.CPUDispatcher):
            f = obj.py_func
            g[name] = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__,
                                         f.__closure__)
    return types.SimpleNamespace(**{k: v for k, v in g.items() if callable(v)})


def _scene(dtype, seed):
    from tests.rasterizers.test_numba_parallel import TorchRasterizer, _camera, random_scene

    scene = [t.to(dtype) for t in random_scene(seed, 60, 3, spread=(0.5, 0.4, 0.6),
                                               scale=(0.05, 0.4), opacity=(0.3, 1.0))]
    cam = _camera(13, 9, dtype=dtype)  # odd sizes: rows not a multiple of the parts
    rast = TorchRasterizer(kernel="numba")
    with torch.no_grad():
        proj = rast.project(*scene[:4], cam)
        frags = rast.fragments(proj)
    return scene, cam, proj, frags


# 2 and 3 parts: more parts than rows-per-part patterns; 1 part would check bounds only
@pytest.mark.parametrize("dtype, parts", [(torch.float32, 2), (torch.float32, 3),
                                          (torch.float64, 3)])
def test_raster_kernels_index_in_range_without_races(dtype, parts):
    from psplat.rasterizers import _numba_ewa_kernels as kmod
    from psplat.rasterizers.sparse_ops import depth_ranks
    from psplat.rasterizers.torch_3dgs import (ALPHA_MAX, _candidate_limit, _pack_params,
                                              _pixel_boxes)

    scene, cam, proj, frags = _scene(dtype, seed=5 + parts)
    py = _python_kernels(kmod)
    k = numba_ewa._kernels()
    params = _pack_params(proj).detach()
    prm = numba_ewa._np(params)
    boxes, lim2 = _pixel_boxes(params, cam.width, cam.height)
    consts = np.array([0.5, 9.0, 1 / 255, ALPHA_MAX, 2.0, 0.0], dtype=prm.dtype)
    xs, ys = numba_ewa._centres(cam.width, cam.height, prm.dtype)
    inputs = [prm, numba_ewa._np(depth_ranks(proj.depths)[1]),
              *(numba_ewa._np(b) for b in (boxes.x0, boxes.y0, boxes.bw, boxes.bh)),
              numba_ewa._np(_candidate_limit(lim2)), consts]
    a_in = [_audited(a) for a in inputs]
    a_xs, a_ys = _audited(xs), _audited(ys)

    def same(compiled, audited, exact=True):
        for j, (c, a) in enumerate(zip(compiled, audited)):
            if exact is True or j in exact:
                assert np.array_equal(c, np.asarray(a))
            else:
                np.testing.assert_allclose(c, np.asarray(a), rtol=1e-5, atol=1e-6)

    frag = k[0](*inputs, np.log(1e-4), xs, ys, parts)
    # the list exactly; alpha to an ulp (Python's float32 exp vs the compiled one)
    same(frag, py.fragments(*a_in, np.log(1e-4), a_xs, a_ys, parts), exact=(0, 1))
    crow, gid, alpha = frag
    assert gid.shape[0] > 50 and np.diff(crow).max() > 3  # overlaps: real lists
    feats = numba_ewa._np(scene[4][proj.ids])
    depths = numba_ewa._np(proj.depths)
    a_list = [_audited(a) for a in (crow, gid, alpha)]
    a_f, a_z = _audited(feats), _audited(depths)
    same([k[6](prm, crow, gid, xs, ys, prm.dtype.type(ALPHA_MAX), parts)],
         [py.fragment_alpha(a_in[0], a_list[0], a_list[1], a_xs, a_ys,
                            prm.dtype.type(ALPHA_MAX), parts)], exact=())
    same(k[1](crow, gid, alpha, feats, depths, cam.width, parts),
         py.blend(*a_list, a_f, a_z, cam.width, parts), exact=())
    same(k[3](*inputs, 1e-4, xs, ys, feats, depths, parts),
         py.render_direct(*a_in, 1e-4, a_xs, a_ys, a_f, a_z, parts), exact=())
    gen = np.random.default_rng(parts)
    n_pix = cam.width * cam.height
    g = (gen.standard_normal((n_pix, feats.shape[1])).astype(feats.dtype),
         gen.standard_normal(n_pix), gen.standard_normal(n_pix))
    max_len = int(np.diff(crow).max())
    same(k[2](prm, crow, gid, alpha, xs, ys, feats, depths, prm.dtype.type(ALPHA_MAX), *g,
              parts, max_len),
         py.blend_backward(a_in[0], *a_list, a_xs, a_ys, a_f, a_z,
                           prm.dtype.type(ALPHA_MAX), *(_audited(t) for t in g), parts,
                           max_len), exact=())


def test_projection_kernels_index_in_range_without_races():
    from psplat.rasterizers import _numba_project_kernels as kmod

    scene, cam, proj, _ = _scene(torch.float64, seed=3)
    py = _python_kernels(kmod)
    k = numba_ewa._kernels()
    m, q, s = (numba_ewa._np(t) for t in scene[:3])
    view = cam.viewmat.double().numpy()
    consts = numba_ewa.projection_constants(cam, cam.near, cam.far, 0.3, 1.3)
    a = [_audited(t) for t in (m, q, s, view, consts)]
    fwd = k[4](m, q, s, view, consts)
    for c, p in zip(fwd, py.project_forward(*a)):
        np.testing.assert_allclose(c, np.asarray(p), rtol=1e-12, atol=1e-12)
    ids = np.flatnonzero(fwd[4])
    assert 0 < ids.shape[0] < m.shape[0]  # some culled: ids index a subset
    gen = np.random.default_rng(0)
    g = (gen.standard_normal((ids.shape[0], 2)), gen.standard_normal((ids.shape[0], 3)),
         gen.standard_normal(ids.shape[0]))
    bwd = k[5](m, q, s, view, consts, ids, *g)
    for c, p in zip(bwd, py.project_backward(*a, _audited(ids), *(_audited(t) for t in g))):
        np.testing.assert_allclose(c, np.asarray(p), rtol=1e-9, atol=1e-12)


def test_the_audit_catches_a_race_and_a_stray_index():
    # the checks themselves: iterations writing one element, and a negative / past-the-end one
    def racy(n):
        out = np.zeros(4)  # noqa: F841 (replaced below by the shim's)
        for i in _prange(n):
            shared[0] = i

    shared = _np_shim().zeros(4)
    with pytest.raises(Violation, match="wrote"):
        racy(2)
    racy(1)  # one iteration: no race
    with pytest.raises(Violation, match="negative"):
        shared[-2] = 1.0
    with pytest.raises(Violation, match="past"):
        shared[4]
