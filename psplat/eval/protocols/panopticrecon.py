"""The PanopticRecon++ evaluation (the protocol of the PanopticSplatting paper's Table I).

Re-stated from the rules of PanopticRecon++'s public scripts `eval/eval_segmentation_scannet.py` and
`eval/eval_segmentation_scannetpp.py` (yuxuan1206/PanopticRecon_plus, commit 506d599); docs/metrics.md
puts them beside the psplat and Panoptic Lifting rules.  In short, over all frames stacked:

- frames are NEAREST-resized (PIL's convention) to the variant's size, the ground truth is mapped to
  evaluation labels through the scene's label map (`label_map.py`); ScanNet++ zeroes GT instance
  ids above 10 000;
- segments: instance id 0 is void, but the id-0 pixels of an evaluated class form one extra segment
  per class; every other instance takes the majority class of its pixels (smallest class on a tie):
  a non-evaluated majority makes it void, instances of one stuff class are merged into one segment;
- a same-class (GT, prediction) pair with IoU > 0.1 (ScanNet) / > 0.3 (ScanNet++) is a true positive,
  where IoU = |P∩G| / (|P| + |G| - |P∩G| - |P ∩ GT-void|); pairs are not one-to-one, so one GT
  object split into three qualifying predictions gives three TPs.  Unmatched GT segments are FN;
  an unmatched prediction is FP unless more than half of it lies on GT void (GT instance 0 after the
  segment rules).  PQ, SQ, RQ are averaged over **every evaluated class** (0 for a class without
  TP, FP or FN); no small-class filter;
- mIoU / mAcc per frame, on the pixels whose GT label is evaluated, for each evaluated class
  present in that frame's GT; a class's value is its mean over those frames; the mean runs over
  every evaluated class (0 for a class in no frame);
- mCov / mWCov: each GT thing instance (majority class a thing) is covered by the raw predicted id
  (> 0, class-agnostic, smallest id on a tie) of largest intersection; IoU against that id's
  whole mask over all pixels (GT void included); mean and GT-area-weighted mean.

No pixel is removed for GT void anywhere: void only enters through the rules above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image

from .._counting import as_int_array, compact, pair_counts
from .label_map import LabelMap

KEYS = ("pq", "sq", "rq", "miou", "macc", "mcov", "mwcov", "match_iou")


@dataclass(frozen=True)
class Variant:
    name: str
    #: a same-class pair is a true positive when its IoU is above this
    tp_iou: float
    #: (width, height) of the dataset's frames; they are scored at this size // factor
    native_size: tuple[int, int]
    factor: int = 4
    #: GT instance ids above this become 0 (ScanNet++'s unannotated ids); None = keep all
    max_gt_instance: int | None = None

    @property
    def reference_size(self) -> tuple[int, int]:
        return self.native_size[0] // self.factor, self.native_size[1] // self.factor


VARIANTS = {
    "scannet": Variant("scannet", 0.1, (1296, 968)),
    "scannetpp": Variant("scannetpp", 0.3, (1168, 779), max_gt_instance=10_000),
}
SIZE_MODES = ("auto", "reference", "none")


def variant_of(name: str) -> Variant:
    if name not in VARIANTS:
        raise ValueError(f"panopticrecon variant must be one of {sorted(VARIANTS)}, got {name!r}")
    return VARIANTS[name]


def scoring_size(variant: Variant, frame_size: tuple[int, int], size="auto") -> tuple[int, int] | None:
    """The (width, height) frames are resized to, or None to score them as they are.

    size: "reference" = the reference's rule, always the variant's native size // 4;
    "auto" = that when the frames are at the native size, else their own size (psplat renders of
    another size are not stretched); "none" = as they are; or an explicit (width, height).
    """
    if isinstance(size, str):
        if size not in SIZE_MODES:
            raise ValueError(f"panopticrecon size must be one of {SIZE_MODES} or (width, height), got {size!r}")
        if size == "none" or (size == "auto" and tuple(frame_size) != variant.native_size):
            return None
        return variant.reference_size
    w, h = (int(v) for v in size)
    if w <= 0 or h <= 0:
        raise ValueError(f"panopticrecon size must be positive, got {size!r}")
    return w, h


def _nearest_index(n_in: int, n_out: int) -> np.ndarray:
    """Source index of each output column under PIL's NEAREST resize (asked of PIL itself, so that its
    fixed-point rounding is reproduced exactly)."""
    ramp = Image.fromarray(np.arange(n_in, dtype=np.int32)[None, :])
    return np.asarray(ramp.resize((n_out, 1), Image.NEAREST), dtype=np.int64)[0]


def resize_nearest(maps: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """[F, H, W] label maps -> [F, h, w] for size (w, h), like PIL's resize(size, NEAREST) per frame.

    PIL's nearest affine resize has no rotation, so rows and columns are picked independently.
    """
    w, h = size
    _, H, W = maps.shape
    if (W, H) == (w, h):
        return maps
    return maps[:, _nearest_index(H, h)][:, :, _nearest_index(W, w)]


# ----------------------------------------------------------------------------------------------
# segments
# ----------------------------------------------------------------------------------------------

def _majority(idx: np.ndarray, n: int, sem: np.ndarray) -> np.ndarray:
    """[n] the most frequent `sem` of each index 0..n-1 in `idx` (smallest class on a tie)."""
    ii, cc, cnt = pair_counts(idx, n, sem, int(sem.max()) + 1 if sem.size else 1)
    order = np.lexsort((cc, -cnt, ii))
    ii, cc = ii[order], cc[order]
    first = np.r_[True, ii[1:] != ii[:-1]][: ii.size]
    out = np.zeros(n, np.int64)
    out[ii[first]] = cc[first]
    return out


@dataclass
class Segments:
    index: np.ndarray  # [N] segment of each pixel, 0 = void
    cls: np.ndarray    # [S] class of each segment (-1 for void at 0)
    area: np.ndarray   # [S] pixel count
    thing_ids: np.ndarray  # raw instance ids whose majority class is an evaluated thing


def segments(sem: np.ndarray, inst: np.ndarray, evaluated: np.ndarray, thing: dict[int, int]) -> Segments:
    """The reference's segment rules over stacked, flat [N] label / instance maps (module docstring)."""
    size = max(int(sem.max()) if sem.size else 0, int(evaluated.max())) + 1
    ev_lut = np.zeros(size, bool)
    ev_lut[evaluated] = True
    flag = np.full(size, -1, np.int64)  # thing flag of each evaluated label; -1 = neither thing nor stuff
    for c in evaluated:
        flag[c] = thing.get(int(c), -1)

    ids, idx = compact(inst)
    maj = _majority(idx, ids.size, sem)
    kept = ev_lut[maj] & (ids != 0)
    # Per instance: 0 void; 1+size+class = the merged segment of a stuff class; 1+2*size+k = its own.
    code = np.zeros(ids.size, np.int64)
    stuff = kept & (flag[maj] == 0)
    code[stuff] = 1 + size + maj[stuff]
    own = kept & ~stuff
    code[own] = 1 + 2 * size + np.flatnonzero(own)
    key = code[idx]
    on_zero = inst == 0
    zs = sem[on_zero]
    key[on_zero] = np.where(ev_lut[zs], 1 + zs, 0)  # id 0 of an evaluated class: one segment per class

    keys, seg = compact(key)
    if keys.size == 0 or keys[0] != 0:  # index 0 is always void
        keys = np.concatenate([[0], keys])
        seg = seg + 1
    cls = np.where(keys <= size, keys - 1,
                   np.where(keys <= 2 * size, keys - 1 - size, maj[np.maximum(keys - 1 - 2 * size, 0)]))
    cls[0] = -1
    return Segments(seg, cls, np.bincount(seg, minlength=keys.size), ids[kept & (flag[maj] == 1)])


# ----------------------------------------------------------------------------------------------
# metrics
# ----------------------------------------------------------------------------------------------

def _ratio(num, den):
    num, den = np.asarray(num, float), np.asarray(den, float)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def panoptic(p: Segments, g: Segments, evaluated: np.ndarray, tp_iou: float) -> dict:
    ig, ip, inter = pair_counts(g.index, g.cls.size, p.index, p.cls.size)
    p_on_void = np.zeros(p.cls.size, np.int64)
    p_on_void[ip[ig == 0]] = inter[ig == 0]
    cand = (ig > 0) & (ip > 0) & (g.cls[ig] == p.cls[ip])
    ig, ip, inter = ig[cand], ip[cand], inter[cand]
    iou = inter / (p.area[ip] + g.area[ig] - inter - p_on_void[ip])
    tp_pair = iou > tp_iou  # many-to-many: every qualifying pair counts

    n = int(max(evaluated.max(), g.cls.max(), p.cls.max())) + 1
    tp = np.bincount(g.cls[ig[tp_pair]], minlength=n)
    iou_sum = np.bincount(g.cls[ig[tp_pair]], weights=iou[tp_pair], minlength=n)
    g_hit = np.zeros(g.cls.size, bool)
    p_hit = np.zeros(p.cls.size, bool)
    g_hit[ig[tp_pair]] = True
    p_hit[ip[tp_pair]] = True
    g_hit[0] = p_hit[0] = True  # void is no segment
    fn = np.bincount(g.cls[~g_hit], minlength=n)
    is_fp = ~p_hit & (2 * p_on_void <= p.area)
    fp = np.bincount(p.cls[is_fp], minlength=n)

    den = tp + 0.5 * fp + 0.5 * fn
    pq_c, sq_c, rq_c = _ratio(iou_sum, den), _ratio(iou_sum, tp), _ratio(tp, den)
    e = evaluated
    per_class = {int(c): {"pq": float(pq_c[c]), "sq": float(sq_c[c]), "rq": float(rq_c[c]), "tp": int(tp[c]),
                          "fp": int(fp[c]), "fn": int(fn[c]), "iou_sum": float(iou_sum[c])} for c in e}
    return {"pq": float(pq_c[e].mean()), "sq": float(sq_c[e].mean()), "rq": float(rq_c[e].mean()),
            "match_iou": float(iou[tp_pair].mean()) if tp_pair.any() else 0.0, "per_class": per_class}


def semantic(pred_sem: np.ndarray, gt_sem: np.ndarray, evaluated: np.ndarray) -> dict:
    """Per-frame mIoU / mAcc.  pred_sem, gt_sem: [F, P] (GT in label space)."""
    f_count = gt_sem.shape[0]
    k = int(evaluated.max()) + 2
    other = k - 1  # any predicted class that is not evaluated: it is no class's TP or FP
    ev_lut = np.zeros(max(k, int(gt_sem.max()) + 1, int(pred_sem.max()) + 1), bool)
    ev_lut[evaluated] = True
    frame = np.broadcast_to(np.arange(f_count)[:, None], gt_sem.shape)
    m = ev_lut[gt_sem]
    g, p, f = gt_sem[m], pred_sem[m], frame[m]
    p = np.where(ev_lut[p], p, other)
    tp = np.bincount(f * k + g, weights=(g == p), minlength=f_count * k).reshape(f_count, k)
    n_gt = np.bincount(f * k + g, minlength=f_count * k).reshape(f_count, k)
    n_pred = np.bincount(f * k + p, minlength=f_count * k).reshape(f_count, k)
    present = n_gt > 0
    iou = _ratio(tp, n_gt + n_pred - tp)
    acc = _ratio(tp, n_gt)
    frames = present.sum(0)
    iou_c = _ratio((iou * present).sum(0), frames)[evaluated]
    acc_c = _ratio((acc * present).sum(0), frames)[evaluated]
    return {"miou": float(iou_c.mean()), "macc": float(acc_c.mean()),
            "iou": dict(zip(evaluated.tolist(), iou_c.tolist())), "acc": dict(zip(evaluated.tolist(), acc_c.tolist())),
            "frames": dict(zip(evaluated.tolist(), frames[evaluated].tolist()))}


def coverage(pred_inst: np.ndarray, gt_inst: np.ndarray, thing_ids: np.ndarray) -> dict:
    """mCov / mWCov of the GT thing instances by raw predicted ids; flat [N] maps, all pixels."""
    if thing_ids.size == 0:
        return {"mcov": 0.0, "mwcov": 0.0, "coverage": {}}  # the reference gives NaN (an empty mean)
    lut = np.zeros(max(int(gt_inst.max()), int(thing_ids.max())) + 1, np.int64)
    lut[thing_ids] = np.arange(1, thing_ids.size + 1)
    g = lut[gt_inst]  # 1..T for a thing instance's pixels, 0 elsewhere
    g_area = np.bincount(g, minlength=thing_ids.size + 1)[1:]
    p_ids, p_idx = compact(pred_inst)
    p_area = np.bincount(p_idx, minlength=p_ids.size)
    sel = (g > 0) & (pred_inst > 0)
    ig, ip, inter = pair_counts(g[sel] - 1, thing_ids.size, p_idx[sel], p_ids.size)
    order = np.lexsort((ip, -inter, ig))  # per GT instance: largest overlap, then smallest id
    ig, ip, inter = ig[order], ip[order], inter[order]
    first = np.r_[True, ig[1:] != ig[:-1]][: ig.size]
    ig, ip, inter = ig[first], ip[first], inter[first]
    cov = np.zeros(thing_ids.size)
    cov[ig] = inter / (p_area[ip] + g_area[ig] - inter)
    return {"mcov": float(cov.mean()), "mwcov": float((g_area * cov).sum() / g_area.sum()),
            "coverage": dict(zip(thing_ids.tolist(), cov.tolist()))}


def score(pred_sem, pred_inst, gt_sem, gt_inst, label_map: LabelMap, variant: str | Variant = "scannet",
          size="auto") -> dict:
    """PanopticRecon++'s PQ, SQ, RQ, mIoU, mAcc, mCov, mWCov of stacked frames.

    pred_sem, pred_inst, gt_sem, gt_inst: [F, H, W] (or one [H, W] frame) non-negative integer maps,
    numpy or torch; gt_sem holds the scene's ground-truth ids (mapped through `label_map`), pred_sem
    labels.  variant: "scannet" (TP IoU > 0.1) | "scannetpp" (> 0.3, GT ids > 10 000 zeroed).
    size: see `scoring_size`.

    Returns {pq, sq, rq, miou, macc, mcov, mwcov, match_iou} as floats in [0, 1] (match_iou: the mean
    IoU of the true-positive pairs, the reference's panoptic-table "mIoU" column), plus "per_class",
    "semantic", "coverage" details, "size" (the scored (w, h)) and "variant".
    """
    v = variant if isinstance(variant, Variant) else variant_of(variant)
    names = ("pred_sem", "pred_inst", "gt_sem", "gt_inst")
    raw = [x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)
           for x in (pred_sem, pred_inst, gt_sem, gt_inst)]
    if len({m.shape for m in raw}) != 1 or raw[0].ndim not in (2, 3):
        raise ValueError(f"panopticrecon: expected four [F, H, W] maps of one shape, got {[m.shape for m in raw]}")
    raw = [m[None] if m.ndim == 2 else m for m in raw]
    if raw[0].size == 0:
        raise ValueError("panopticrecon: no pixels to score")
    frame_size = (raw[0].shape[2], raw[0].shape[1])
    target = scoring_size(v, frame_size, size)
    if target is not None:  # before widening to int64: native ScanNet stacks are large
        raw = [resize_nearest(m, target) for m in raw]
    ps, pi, gs, gi = (as_int_array(m, n) for m, n in zip(raw, names))
    if v.max_gt_instance is not None:  # elementwise, so it commutes with the nearest resize
        gi = np.where(gi > v.max_gt_instance, 0, gi)
    gs = label_map.remap_gt(gs)
    evaluated, thing = label_map.evaluated, label_map.thing_flags()

    sem = semantic(ps.reshape(ps.shape[0], -1), gs.reshape(gs.shape[0], -1), evaluated)
    ps, pi, gs, gi = (m.reshape(-1) for m in (ps, pi, gs, gi))
    g_seg = segments(gs, gi, evaluated, thing)
    cov = coverage(pi, gi, g_seg.thing_ids)  # raw predicted ids, before the prediction's segment rules
    pan = panoptic(segments(ps, pi, evaluated, thing), g_seg, evaluated, v.tp_iou)
    return {"pq": pan["pq"], "sq": pan["sq"], "rq": pan["rq"], "miou": sem["miou"], "macc": sem["macc"],
            "mcov": cov["mcov"], "mwcov": cov["mwcov"], "match_iou": pan["match_iou"],
            "per_class": pan["per_class"], "semantic": sem, "coverage": cov["coverage"],
            "size": target or frame_size,
            "variant": v.name}
