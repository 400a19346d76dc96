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

`score` takes stacked frames; `PanopticReconTally` takes them one at a time (a frame-by-frame
evaluation) and gives the same figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image

from .._counting import as_int_array, compact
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
# weighted counting: every rule below runs on distinct (frame, GT id, GT label, pred id, pred label)
# rows with pixel counts, so frames can be added one at a time (PanopticReconTally)
# ----------------------------------------------------------------------------------------------

def _pairs(a: np.ndarray, na: int, b: np.ndarray, nb: int, w: np.ndarray):
    """Weighted joint histogram: a [M] in 0..na-1, b [M] in 0..nb-1, w [M] pixel counts ->
    (ia, ib, pixels) of the pairs that occur, sorted by (ia, ib)."""
    keys, inv = compact(a * nb + b)
    return keys // nb, keys % nb, _sum(inv, w, keys.size)


def _sum(index: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    """int64 [n]: pixel counts w summed per index (float sums are exact below 2^53 pixels)."""
    return np.rint(np.bincount(index, weights=w, minlength=n)).astype(np.int64)


def _majority(idx: np.ndarray, n: int, sem: np.ndarray, w: np.ndarray) -> np.ndarray:
    """[n] the class with most pixels of each index 0..n-1 (smallest class on a tie)."""
    ii, cc, cnt = _pairs(idx, n, sem, int(sem.max()) + 1 if sem.size else 1, w)
    order = np.lexsort((cc, -cnt, ii))
    ii, cc = ii[order], cc[order]
    first = np.r_[True, ii[1:] != ii[:-1]][: ii.size]
    out = np.zeros(n, np.int64)
    out[ii[first]] = cc[first]
    return out


@dataclass
class Segments:
    index: np.ndarray  # [M] segment of each row, 0 = void
    cls: np.ndarray    # [S] class of each segment (-1 for void at 0)
    area: np.ndarray   # [S] pixel count
    thing_ids: np.ndarray  # raw instance ids whose majority class is an evaluated thing


def segments(sem: np.ndarray, inst: np.ndarray, w: np.ndarray, evaluated: np.ndarray,
             thing: dict[int, int]) -> Segments:
    """The reference's segment rules (module docstring) over rows of (label, instance id) [M] with
    pixel counts w [M]."""
    size = max(int(sem.max()) if sem.size else 0, int(evaluated.max())) + 1
    ev_lut = np.zeros(size, bool)
    ev_lut[evaluated] = True
    flag = np.full(size, -1, np.int64)  # thing flag of each evaluated label; -1 = neither thing nor stuff
    for c in evaluated:
        flag[c] = thing.get(int(c), -1)

    ids, idx = compact(inst)
    maj = _majority(idx, ids.size, sem, w)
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
    return Segments(seg, cls, _sum(seg, w, keys.size), ids[kept & (flag[maj] == 1)])


def _ratio(num, den):
    num, den = np.asarray(num, float), np.asarray(den, float)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def panoptic(p: Segments, g: Segments, w: np.ndarray, evaluated: np.ndarray, tp_iou: float) -> dict:
    ig, ip, inter = _pairs(g.index, g.cls.size, p.index, p.cls.size, w)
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


def semantic(frame: np.ndarray, gt_sem: np.ndarray, pred_sem: np.ndarray, w: np.ndarray, n_frames: int,
             evaluated: np.ndarray) -> dict:
    """Per-frame mIoU / mAcc from rows of (frame, GT label, predicted label) [M] with pixel counts w."""
    k = int(evaluated.max()) + 2
    other = k - 1  # any predicted class that is not evaluated: it is no class's TP or FP
    ev_lut = np.zeros(max(k, int(gt_sem.max()) + 1, int(pred_sem.max()) + 1), bool)
    ev_lut[evaluated] = True
    m = ev_lut[gt_sem]
    f, g, p, w = frame[m], gt_sem[m], pred_sem[m], w[m]
    p = np.where(ev_lut[p], p, other)
    size = n_frames * k
    tp = _sum(f * k + g, np.where(g == p, w, 0), size).reshape(n_frames, k)
    n_gt = _sum(f * k + g, w, size).reshape(n_frames, k)
    n_pred = _sum(f * k + p, w, size).reshape(n_frames, k)
    present = n_gt > 0
    iou = _ratio(tp, n_gt + n_pred - tp)
    acc = _ratio(tp, n_gt)
    frames = present.sum(0)
    iou_c = _ratio((iou * present).sum(0), frames)[evaluated]
    acc_c = _ratio((acc * present).sum(0), frames)[evaluated]
    return {"miou": float(iou_c.mean()), "macc": float(acc_c.mean()),
            "iou": dict(zip(evaluated.tolist(), iou_c.tolist())), "acc": dict(zip(evaluated.tolist(), acc_c.tolist())),
            "frames": dict(zip(evaluated.tolist(), frames[evaluated].tolist()))}


def coverage(pred_inst: np.ndarray, gt_inst: np.ndarray, w: np.ndarray, thing_ids: np.ndarray) -> dict:
    """mCov / mWCov of the GT thing instances by raw predicted ids; rows [M] with pixel counts w."""
    if thing_ids.size == 0:
        return {"mcov": 0.0, "mwcov": 0.0, "coverage": {}}  # the reference gives NaN (an empty mean)
    lut = np.zeros(max(int(gt_inst.max()), int(thing_ids.max())) + 1, np.int64)
    lut[thing_ids] = np.arange(1, thing_ids.size + 1)
    g = lut[gt_inst]  # 1..T for a thing instance's rows, 0 elsewhere
    g_area = _sum(g, w, thing_ids.size + 1)[1:]
    p_ids, p_idx = compact(pred_inst)
    p_area = _sum(p_idx, w, p_ids.size)
    sel = (g > 0) & (pred_inst > 0)
    ig, ip, inter = _pairs(g[sel] - 1, thing_ids.size, p_idx[sel], p_ids.size, w[sel])
    order = np.lexsort((ip, -inter, ig))  # per GT instance: largest overlap, then smallest id
    ig, ip, inter = ig[order], ip[order], inter[order]
    first = np.r_[True, ig[1:] != ig[:-1]][: ig.size]
    ig, ip, inter = ig[first], ip[first], inter[first]
    cov = np.zeros(thing_ids.size)
    cov[ig] = inter / (p_area[ip] + g_area[ig] - inter)
    return {"mcov": float(cov.mean()), "mwcov": float((g_area * cov).sum() / g_area.sum()),
            "coverage": dict(zip(thing_ids.tolist(), cov.tolist()))}


# ----------------------------------------------------------------------------------------------
# frames in, metrics out
# ----------------------------------------------------------------------------------------------

_NAMES = ("pred_sem", "pred_inst", "gt_sem", "gt_inst")
_KEY_LIMIT = 2.0 ** 62  # a frame's distinct (id, label, id, label) rows are keyed by one int64 below this


class PanopticReconTally:
    """PanopticRecon++'s metrics of frames added one at a time (or as [F, H, W] stacks).

    Each frame is resized, mapped and reduced to its distinct (GT id, GT label, predicted id,
    predicted label) pixel counts, so memory grows with the segments a frame holds, not its pixels;
    `evaluate` applies the scene-level rules to all frames at once, exactly as on the stacked maps.
    """

    def __init__(self, label_map: LabelMap, variant: str | Variant = "scannet", size="auto"):
        self.label_map = label_map
        self.variant = variant if isinstance(variant, Variant) else variant_of(variant)
        self.size = size
        self.scored_size: tuple[int, int] | None = None
        self.num_frames = 0
        self._rows: list[np.ndarray] = []  # [M, 5] frame, GT id, GT label, pred id, pred label
        self._w: list[np.ndarray] = []     # [M] pixels

    def add(self, pred_sem, pred_inst, gt_sem, gt_inst) -> None:
        """One frame [H, W] or frames [F, H, W] of non-negative integer maps (numpy or torch); gt_sem
        holds the scene's ground-truth ids (mapped through the label map), pred_sem labels."""
        raw = [x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)
               for x in (pred_sem, pred_inst, gt_sem, gt_inst)]
        if len({m.shape for m in raw}) != 1 or raw[0].ndim not in (2, 3):
            raise ValueError(f"panopticrecon: expected four [H, W] or [F, H, W] maps of one shape, "
                             f"got {[m.shape for m in raw]}")
        raw = [m[None] if m.ndim == 2 else m for m in raw]
        frame_size = (raw[0].shape[2], raw[0].shape[1])
        target = scoring_size(self.variant, frame_size, self.size)
        if target is not None:  # before widening to int64: native ScanNet frames are large
            raw = [resize_nearest(m, target) for m in raw]
        scored = target or frame_size
        if self.scored_size is not None and scored != self.scored_size:
            raise ValueError(f"panopticrecon: frames scored at {self.scored_size} and now {scored}: "
                             "all frames of a scene must have one size")
        self.scored_size = scored
        ps, pi, gs, gi = (as_int_array(m, n) for m, n in zip(raw, _NAMES))
        if v_max := self.variant.max_gt_instance:  # elementwise, so it commutes with the nearest resize
            gi = np.where(gi > v_max, 0, gi)
        gs = self.label_map.remap_gt(gs)
        for f in range(ps.shape[0]):
            cols = [gi[f].reshape(-1), gs[f].reshape(-1), pi[f].reshape(-1), ps[f].reshape(-1)]
            uniq, idx = zip(*(compact(c) for c in cols))
            if np.prod([float(u.size) for u in uniq]) < _KEY_LIMIT:
                key = idx[0]
                for u, i in zip(uniq[1:], idx[1:]):  # mixed radix over the frame's own distinct values
                    key = key * u.size + i
                keys, inv = compact(key) if key.size else (key, key)
                found = np.empty((keys.size, 4), np.int64)
                rest = keys
                for j in (3, 2, 1, 0):
                    found[:, j] = uniq[j][rest % uniq[j].size]
                    rest = rest // uniq[j].size
            else:  # too many distinct values for one int64 key (noise-like maps): sort the rows
                found, inv = np.unique(np.stack(cols, 1), axis=0, return_inverse=True)
                inv = inv.reshape(-1)
            self._rows.append(np.concatenate([np.full((found.shape[0], 1), self.num_frames), found], 1))
            self._w.append(np.bincount(inv, minlength=found.shape[0]).astype(np.int64))
            self.num_frames += 1

    def with_void_segments(self, segments: np.ndarray) -> "PanopticReconTally":
        """A copy with the predicted (label, id) segments [K, 2] set to void (0, 0) in every frame, as
        psplat's small-segment rule rewrites the prediction after all frames are seen."""
        out = PanopticReconTally(self.label_map, self.variant, self.size)
        out.scored_size, out.num_frames, out._w = self.scored_size, self.num_frames, list(self._w)
        seg = np.asarray(segments, np.int64).reshape(-1, 2)
        out._rows = []
        for rows in self._rows:
            radix = int(max(rows[:, 3].max(initial=0), seg[:, 1].max(initial=0))) + 1
            hit = np.isin(rows[:, 4] * radix + rows[:, 3], seg[:, 0] * radix + seg[:, 1])
            if hit.any():
                rows = rows.copy()
                rows[hit, 3:] = 0
            out._rows.append(rows)
        return out

    def metrics(self, split: str = "test") -> dict[str, float]:
        """evaluate()'s figures as metrics.json keys `<split>/panopticrecon/<key>` (floats only)."""
        m = self.evaluate()
        return {f"{split}/panopticrecon/{k}": float(m[k]) for k in KEYS}

    def evaluate(self) -> dict:
        """{pq, sq, rq, miou, macc, mcov, mwcov, match_iou} as floats in [0, 1] (match_iou: the mean IoU
        of the true-positive pairs, the reference's panoptic-table "mIoU" column), plus "per_class",
        "semantic", "coverage" details, "size" (the scored (w, h)) and "variant"."""
        if not self.num_frames:
            raise ValueError("panopticrecon: no frames to score")
        rows, w = np.concatenate(self._rows), np.concatenate(self._w)
        frame, gi, gs, pi, ps = rows.T
        evaluated, thing = self.label_map.evaluated, self.label_map.thing_flags()
        sem = semantic(frame, gs, ps, w, self.num_frames, evaluated)
        g_seg = segments(gs, gi, w, evaluated, thing)
        cov = coverage(pi, gi, w, g_seg.thing_ids)  # raw predicted ids, before the prediction's segment rules
        pan = panoptic(segments(ps, pi, w, evaluated, thing), g_seg, w, evaluated, self.variant.tp_iou)
        return {"pq": pan["pq"], "sq": pan["sq"], "rq": pan["rq"], "miou": sem["miou"], "macc": sem["macc"],
                "mcov": cov["mcov"], "mwcov": cov["mwcov"], "match_iou": pan["match_iou"],
                "per_class": pan["per_class"], "semantic": sem, "coverage": cov["coverage"],
                "size": self.scored_size, "variant": self.variant.name}


def score(pred_sem, pred_inst, gt_sem, gt_inst, label_map: LabelMap, variant: str | Variant = "scannet",
          size="auto") -> dict:
    """PanopticRecon++'s PQ, SQ, RQ, mIoU, mAcc, mCov, mWCov of stacked frames [F, H, W] (or one
    [H, W] frame); see PanopticReconTally.evaluate for the keys.

    variant: "scannet" (TP IoU > 0.1) | "scannetpp" (> 0.3, GT ids > 10 000 zeroed); size: see
    `scoring_size`; gt_sem holds the scene's ground-truth ids (mapped through `label_map`).
    """
    tally = PanopticReconTally(label_map, variant, size)
    tally.add(pred_sem, pred_inst, gt_sem, gt_inst)
    return tally.evaluate()
