"""Remove or keep objects of a trained run: the functions behind the viewer's edit buttons.

    python -m psplat.tools.edit <run> remove=3,chair out=<new run folder>
    python -m psplat.tools.edit <run> keep=5 out=<new run folder> [floaters=false] [floater_prob=0.2] [eval=false]

Targets are object ids (as rendered, see psplat/predict/objects.py; with the run's object_groups.pt the
evaluation's grouping: the objects the scores count) and/or class names.  Removal deletes
the Gaussians labelled with the object and, unless floaters=false, the Gaussians *inside the
object's 3D hull* (Delaunay of its Gaussians' centres) of the object's class that give it at
least floater_prob of their instance assignment without it being their argmax: left alone, these low-confidence
Gaussians float where the object was (Gaussian Grouping removes its hull's contents the same
way).  The output folder is a run folder (config, checkpoint, PLY, and unless eval=false the
renders / predictions / metrics of the edited scene), so view, render and psplat.eval take it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from torch import Tensor, nn

from psplat.predict.objects import GaussianLabels, gaussian_labels, parse_targets, select
from psplat.predict.pipeline import evaluate_run
from psplat.tools.run_folder import load_run, save_run
from psplat.train.job import eval_config_of


def inside_hull(points: Tensor, queries: Tensor) -> Tensor:
    """points [P, 3] (the hull's), queries [M, 3] -> bool [M]: inside their convex hull.

    scipy's Delaunay point location; fewer than 4 points, or coplanar ones, have no 3D hull
    and contain nothing.
    """
    from scipy.spatial import Delaunay, QhullError

    if points.shape[0] < 4 or queries.shape[0] == 0:
        return torch.zeros(queries.shape[0], dtype=torch.bool)
    try:
        tri = Delaunay(points.detach().cpu().double().numpy())
    except QhullError:
        return torch.zeros(queries.shape[0], dtype=torch.bool)
    return torch.from_numpy(tri.find_simplex(queries.detach().cpu().double().numpy()) >= 0)


def removal_mask(labels: GaussianLabels, means: Tensor, ids: set[int], classes: set[int],
                 floaters: bool = True, floater_prob: float = 0.2) -> Tensor:
    """bool [N]: the Gaussians to delete for `remove=`."""
    gone = select(labels, ids, classes)
    if not floaters:
        return gone
    objects = set(ids) | set(int(i) for i in torch.unique(labels.instance[gone]).tolist() if i > 0)
    for obj in sorted(objects):
        own = labels.instance == obj
        # same class as the object: stuff (e.g. the floor under a table) is inside a thing's
        # hull too, with arbitrary instance probabilities, and must stay
        weak = (~gone & (labels.semantic == labels.query_class[obj - 1])
                & (labels.instance_probs[:, obj - 1] >= floater_prob))
        cand = torch.nonzero(weak).squeeze(1)
        if cand.numel():
            hit = inside_hull(means[own], means[cand]).to(cand.device)
            gone[cand[hit]] = True
    return gone


def keep_mask(labels: GaussianLabels, ids: set[int], classes: set[int]) -> Tensor:
    """bool [N]: the Gaussians to keep for `keep=` (only the targets' own)."""
    return select(labels, ids, classes)


@torch.no_grad()
def keep_gaussians(module, keep: Tensor) -> None:
    """Keep only the rows `keep` [N] bool of every per-Gaussian tensor, in place."""
    store = module.store
    keep = keep.to(next(iter(store.params.values())).device)
    if keep.shape[0] != store.num_gaussians:
        raise ValueError(f"mask has {keep.shape[0]} rows, the run has {store.num_gaussians} Gaussians")
    for name in list(store.params.keys()):
        store.params[name] = nn.Parameter(store.params[name].detach()[keep].clone())
    store.check_aligned()


def edit_mask(module, thing_ids: list[int], class_names: list[str], remove=None, keep=None,
              floaters: bool = True, floater_prob: float = 0.2, groups=None) -> tuple[Tensor, dict]:
    """What one remove= or keep= edit keeps: (bool [N] rows to keep, a note of what is done).
    groups: the run's grouping of queries into objects (`Run.groups`), which the ids refer to."""
    if (remove is None) == (keep is None):
        raise ValueError("give exactly one of remove=<ids or class names> or keep=<...>")
    labels = gaussian_labels(module, thing_ids, groups)
    ids, classes = parse_targets(remove if remove is not None else keep, class_names)
    if remove is not None:
        mask = ~removal_mask(labels, module.base.activate(module.params).means, ids, classes,
                             floaters, floater_prob)
    else:
        mask = keep_mask(labels, ids, classes)
    note = {"op": "remove" if remove is not None else "keep", "objects": sorted(ids),
            "classes": [class_names[c] for c in sorted(classes)], "floaters": floaters,
            "floater_prob": floater_prob, "gaussians_before": labels.num_gaussians,
            "gaussians_after": int(mask.sum())}
    return mask, note


def edit_module(module, thing_ids: list[int], class_names: list[str], remove=None, keep=None,
                floaters: bool = True, floater_prob: float = 0.2) -> dict:
    """Apply one remove= or keep= edit to module in place, ids as the queries (no grouping);
    returns a note of what was done.  A loaded run with its grouping: `edit_run`."""
    mask, note = edit_mask(module, thing_ids, class_names, remove, keep, floaters, floater_prob)
    keep_gaussians(module, mask)
    return note


def edit_run(run, remove=None, keep=None, floaters: bool = True, floater_prob: float = 0.2) -> dict:
    """Apply one edit to a loaded run (`psplat.tools.run_folder.Run`) in place: its module, and its grouping
    of queries into objects (`Run.groups`), which the ids refer to and which keeps them; returns
    the note."""
    classes = run.scene.classes
    mask, note = edit_mask(run.module, classes.thing_ids, classes.names, remove, keep, floaters,
                           floater_prob, run.groups)
    keep_gaussians(run.module, mask)
    if run.groups is not None:  # object ids stay as they were (psplat/predict/objects.py)
        run.groups = run.groups.subset(mask)
    return note


def parse_kv(args: list[str], allowed: set[str]) -> dict[str, str]:
    out = {}
    for a in args:
        if "=" not in a:
            raise SystemExit(f"expected key=value, got '{a}' (keys: {sorted(allowed)})")
        k, v = a.split("=", 1)
        if k not in allowed:
            raise SystemExit(f"unknown option '{k}' (keys: {sorted(allowed)})")
        out[k] = v
    return out


def _bool(v: str) -> bool:
    if v.lower() in ("1", "true", "yes", "on"):
        return True
    if v.lower() in ("0", "false", "no", "off"):
        return False
    raise SystemExit(f"expected true or false, got '{v}'")


def main(argv: list[str] | None = None) -> Path:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        raise SystemExit(0)
    opts = parse_kv(argv[1:], {"remove", "keep", "out", "floaters", "floater_prob", "eval"})
    if "out" not in opts:
        raise SystemExit("out=<new run folder> is required")
    run = load_run(argv[0])
    note = edit_run(run, opts.get("remove"), opts.get("keep"), _bool(opts.get("floaters", "true")),
                    float(opts.get("floater_prob", 0.2)))
    out = write_edited_run(run, opts["out"], [note], _bool(opts.get("eval", "true")))
    print(f"{note['op']}: {note['gaussians_before']} -> {note['gaussians_after']} Gaussians; wrote {out}")
    return out


def write_edited_run(run, out_dir, notes: list[dict], evaluate: bool = True) -> Path:
    """run (its module edited) -> a new run folder; evaluate: also its renders, predictions and
    metrics.json (scored against the scene's ground truth, as after training)."""
    out = save_run(run, out_dir, {"source": str(run.run_dir), "edits": notes})
    if evaluate:
        import json

        # scored with the grouping the edit's ids referred to, not a new one of the edited scene
        metrics, _ = evaluate_run(run.module, run.scene, out, eval_config_of(run.cfg), run.groups)
        metrics["gaussians/count"] = float(run.module.store.num_gaussians)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=1, sort_keys=True))
    return Path(out)


if __name__ == "__main__":
    main()
