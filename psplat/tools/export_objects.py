"""Per-object export: one standard 3DGS PLY per object, one for the background, objects.json.

    psplat export <run folder or checkpoint> <out folder>
    python -m psplat.tools.export_objects <run folder or checkpoint> <out folder>

Each PLY is the standard 3DGS layout (psplat/core/ply.py: x y z, nx ny nz, f_dc_0..2, every SH
band as f_rest_*, opacity, scale_0..2, rot_0..3), which SuperSplat and the 3DGS viewers read,
plus two int properties per Gaussian: `class_id` (its class, an index of the run's classes.json)
and `instance_id` (its object id, 0 in background.ply), the same ids as the whole-scene
point_cloud.ply.  Viewers drop such custom properties, so the panoptic facts are also in the
`objects.json` sidecar: per file its object id, class, Gaussian count, axis-aligned bounding box
and centroid of the Gaussian centres.  `background.ply` holds every Gaussian that is not part of
an object (stuff classes), so the files add up to the scene.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from psplat.core.ply import write_gaussian_ply
from psplat.predict.objects import gaussian_labels, object_table
from psplat.tools.run_folder import load_run


def _entry(name: str, means: torch.Tensor, **facts) -> dict:
    box = ({"bbox_min": means.min(0).values.tolist(), "bbox_max": means.max(0).values.tolist(),
            "centroid": means.mean(0).tolist()} if means.shape[0] else {})
    return {"file": name, "count": int(means.shape[0]), **facts, **box}


@torch.no_grad()
def export_objects(module, classes, out_dir: str | Path, groups=None) -> list[dict]:
    """Write <out>/object_<id>.ply per object, <out>/background.ply and <out>/objects.json;
    groups: the run's grouping of queries into objects (`Run.groups`, psplat/predict/objects.py)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels = gaussian_labels(module, classes.thing_ids, groups)
    geom = module.base.activate(module.params)

    def write(name: str, mask: torch.Tensor) -> None:
        idx = torch.nonzero(mask).squeeze(1)
        write_gaussian_ply(out / name, geom.means[idx], geom.scales[idx], geom.quats[idx],
                           geom.opacities[idx], geom.colors[idx],
                           extra={"class_id": labels.semantic[idx], "instance_id": labels.instance[idx]},
                           sh_rest=None if geom.sh_rest is None else geom.sh_rest[idx])

    entries = []
    for obj in object_table(labels, classes.names):
        mask = labels.instance == obj.id
        write(f"object_{obj.id:03d}.ply", mask)
        entries.append(_entry(f"object_{obj.id:03d}.ply", geom.means[mask], id=obj.id,
                              class_id=obj.class_id, **{"class": obj.class_name}))
    bg = labels.instance == 0
    write("background.ply", bg)
    stuff = sorted({classes.names[c] for c in labels.semantic[bg].unique().tolist()})
    entries.append(_entry("background.ply", geom.means[bg], id=0, class_id=None,
                          **{"class": "background", "classes": stuff}))
    (out / "objects.json").write_text(json.dumps(entries, indent=1))
    return entries


def main(argv: list[str] | None = None) -> Path:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print(__doc__)
        raise SystemExit(0 if argv and argv[0] in ("-h", "--help") else 2)
    run = load_run(argv[0])
    entries = export_objects(run.module, run.scene.classes, argv[1], run.groups)
    print(f"wrote {len(entries) - 1} objects + background ({sum(e['count'] for e in entries)} "
          f"Gaussians) to {argv[1]}")
    return Path(argv[1])


if __name__ == "__main__":
    main()
