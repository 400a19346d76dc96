"""Turn a Hydra multirun folder into the paper's table layout (Markdown + CSV).

    python -m psplat.tools.report multirun/<date>/<time> [--csv table.csv] [--keys pq sq ...]
        [--over-seeds | --over-scenes] [--protocol psplat|panoptic_lifting|panopticrecon] [--rescore]

Each job folder holds `.hydra/overrides.yaml` (its cell of the sweep) and `metrics.json`; a
job that crashed (no metrics.json) is listed with its overrides and no figures.  With
--over-seeds, jobs that differ only in `seed=` become one row of mean ± sample std (n seeds).
With --over-scenes, the paper's per-scene table: one row per scene (its `data=`, `data.root=`,
`data.synthetic.seed=` ... overrides; mean ± std over its seeds), then the mean over the scenes;
one table per remaining configuration.  --protocol picks whose keys are read (`test/<key>` for psplat,
`test/<protocol>/<key>` otherwise) and is named in the header; --rescore scores a job's
`predictions/` export under that protocol when its metrics.json lacks them.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path

import yaml

from psplat.eval.export import read_export
from psplat.eval.protocols import PROTOCOLS, LabelMap, panopticrecon, prefix, prefixed, score
from psplat.eval.table import DEFAULT_KEYS, header_of, markdown, percent

EXTRA = (("gaussians/count", "Gaussians", "{:.0f}"), ("train/peak_mem_mb", "peak MB", "{:.0f}"),
         ("train/step_ms", "step ms", "{:.0f}"), ("train/wall_s", "wall s", "{:.0f}"),
         ("test/psnr", "PSNR", "{:.2f}"))
HIDDEN_OVERRIDES = ("experiment=",)
#: overrides that change no figure (bookkeeping), left out of --over-scenes' configuration names
QUIET_OVERRIDES = ("logger=", "trainer.num_threads=", "trainer.progress_bar=", "hydra.")
#: overrides that name the scene a job ran on (--over-scenes); --scene-key adds more
SCENE_KEYS = ("data", "data.root", "data.scene", "data.synthetic.seed")


def _job_dirs(root: Path) -> list[Path]:
    jobs = [p.parent.parent for p in root.rglob(".hydra/overrides.yaml")]
    return sorted(jobs, key=lambda p: (len(p.parts), p.name))


def _run_name(job: Path) -> str:
    overrides = yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text()) or []
    shown = [o for o in overrides if not o.startswith(HIDDEN_OVERRIDES)]
    return " ".join(shown) or job.name


def collect(root: str | Path) -> list[dict]:
    """One row per job: {'run': overrides, 'metrics': {...} or None, 'dir': path}."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"multirun folder not found: {root}")
    jobs = _job_dirs(root)
    if not jobs:
        raise FileNotFoundError(f"{root}: no Hydra job folders (.hydra/overrides.yaml) inside")
    rows = []
    for job in jobs:
        m = job / "metrics.json"
        rows.append({"run": _run_name(job), "dir": str(job),
                     "metrics": json.loads(m.read_text()) if m.is_file() else None})
    return rows


def aggregate_seeds(rows: list[dict]) -> list[dict]:
    """Merge jobs whose overrides differ only in seed= into {'run', 'metrics': mean, 'std', 'n'}.

    Failed jobs (no metrics) are left out of the figures and counted in the row's name; a metric
    is averaged only over the seeds that report it.
    """
    groups: dict[str, list[dict]] = {}
    for r in rows:
        key = " ".join(t for t in r["run"].split() if not t.startswith("seed=")) or "(defaults)"
        groups.setdefault(key, []).append(r)
    out = []
    for key, members in groups.items():
        ok = [r["metrics"] for r in members if r["metrics"] is not None]
        values = {k: [m[k] for m in ok if k in m] for k in sorted({k for m in ok for k in m})}
        mean = {k: statistics.fmean(v) for k, v in values.items()}
        std = {k: statistics.stdev(v) if len(v) > 1 else 0.0 for k, v in values.items()}
        failed = len(members) - len(ok)
        run = f"{key} (n={len(ok)}" + (f", {failed} failed)" if failed else ")")
        out.append({"run": run, "metrics": mean if ok else None, "std": std, "n": len(ok),
                    "dir": ", ".join(r["dir"] for r in members)})
    return out


def _fmt(v, fmt="{:.2f}", sd=None) -> str:
    if v is None:
        return "-"
    return fmt.format(v) + ("" if sd is None else " ± " + fmt.format(sd))


def table(rows: list[dict], keys=DEFAULT_KEYS, protocol: str = "psplat") -> tuple[str, list[list[str]]]:
    """Rows of collect()/aggregate_seeds() -> (Markdown, grid of cells with the header first)."""
    pre = prefix(protocol)
    header = ["run" if protocol == "psplat" else f"run [{protocol}]"] + [header_of(k) for k in keys] + \
        [h for _, h, _ in EXTRA]
    body = []
    for r in rows:
        m, sd = r["metrics"] or {}, r.get("std")
        cells = [r["run"]] + [percent(m.get(pre + k), sd and sd.get(pre + k)) for k in keys]
        cells += [_fmt(m.get(k), fmt, sd=sd and sd.get(k)) for k, _, fmt in EXTRA]
        if r["metrics"] is None and "std" not in r:
            cells[0] += " (no metrics.json: failed?)"
        body.append(cells)
    return markdown(header, body), [header] + body


def rescore(rows: list[dict], protocol: str, variant: str = "scannet") -> int:
    """Fill in `protocol`'s test keys of each job that has a predictions/ export but not the keys
    (e.g. panopticrecon on runs made before the job reported it).  Returns how many jobs were scored.

    The export's label_map.csv is used when present, else the identity map of its classes.json.
    """
    pre, done = prefix(protocol), 0
    for r in rows:
        export = Path(r["dir"]) / "predictions"
        if r["metrics"] is None or f"{pre}pq" in r["metrics"] or not export.is_dir():
            continue  # a failed job, one that has the keys already, or one without an export
        names, ps, pi, gs, gi, classes = read_export(export)
        lm_path = export / "label_map.csv"
        lm = LabelMap.read(lm_path) if lm_path.is_file() else None
        r["metrics"].update(prefixed(protocol, score(protocol, ps, pi, gs, gi, classes, label_map=lm,
                                                     variant=variant)))
        done += 1
    return done


def _scene_and_config(run: str, scene_keys) -> tuple[str, str]:
    """A job's overrides -> (scene, configuration without scene and seed)."""
    scene, config = [], []
    for tok in run.split():
        key, _, value = tok.partition("=")
        if key.lstrip("+~") in scene_keys:
            # a path names the scene by its last part (data.root=/data/scannet/scene0087_02)
            scene.append(f"{key}={Path(value).name}" if "/" in value else tok)
        elif key != "seed" and not tok.startswith(QUIET_OVERRIDES):
            config.append(tok)
    return " ".join(scene) or "(default scene)", " ".join(config)


def over_scenes(rows: list[dict], keys=DEFAULT_KEYS, protocol: str = "psplat",
                scene_keys=SCENE_KEYS) -> list[tuple[str, list[dict], dict]]:
    """Jobs -> [(configuration, scene rows, mean row)], one table per configuration.

    A scene row is the mean ± sample std over that scene's seeds (aggregate_seeds); the mean row is
    the unweighted mean over the scenes of their means, per metric over the scenes that report it,
    named with how many scenes it averages.
    """
    pre = prefix(protocol)
    configs: dict[str, list[dict]] = {}
    for r in rows:
        scene, config = _scene_and_config(r["run"], scene_keys)
        configs.setdefault(config, []).append({**r, "run": " ".join(t for t in (scene, _seed_of(r["run"])) if t)})
    out = []
    for config, members in configs.items():
        scenes = aggregate_seeds(members)  # rows named "<scene> (n=<seeds>)"
        ok = [s["metrics"] for s in scenes if s["metrics"] is not None]
        mean = {}
        for k in keys:
            vals = [m[pre + k] for m in ok if pre + k in m]
            if vals:
                mean[pre + k] = statistics.fmean(vals)
        n_with = len([m for m in ok if any(pre + k in m for k in keys)])
        noun = "scene" if len(scenes) == 1 else "scenes"
        label = f"mean ({n_with} of {len(scenes)} {noun})" if n_with != len(scenes) else f"mean ({len(scenes)} {noun})"
        out.append((config, scenes, {"run": label, "metrics": mean or None, "std": None}))
    return out


def _seed_of(run: str) -> str:
    return " ".join(t for t in run.split() if t.startswith("seed="))


def scenes_table(config: str, scenes: list[dict], mean: dict, keys=DEFAULT_KEYS, protocol: str = "psplat"
                 ) -> tuple[str, list[list[str]]]:
    """One configuration's per-scene table: header names the protocol, rows per scene, then the mean."""
    pre = prefix(protocol)
    header = [f"scene [{protocol}]"] + [header_of(k) for k in keys]
    body = []
    for r in scenes + [mean]:
        m, sd = r["metrics"] or {}, r.get("std") if r.get("n", 0) > 1 else None  # no ± for one seed
        name = r["run"] + ("" if r["metrics"] is not None else " (no metrics.json: failed?)")
        body.append([name] + [percent(m.get(pre + k), sd and sd.get(pre + k)) for k in keys])
    title = f"protocol: {protocol}" + (f"; configuration: {config}" if config else "")
    return title + "\n\n" + markdown(header, body), [header] + body


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("multirun_dir")
    ap.add_argument("--csv", help="also write the table as CSV here (default: <multirun_dir>/report.csv)")
    ap.add_argument("--keys", nargs="+", default=list(DEFAULT_KEYS))
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--over-seeds", action="store_true",
                      help="one row per configuration: mean ± std over the jobs' seed= values")
    mode.add_argument("--over-scenes", action="store_true",
                      help="one row per scene (mean ± std over seeds), then the mean over scenes")
    ap.add_argument("--scene-key", action="append", default=[],
                    help=f"another override that names the scene (besides {', '.join(SCENE_KEYS)})")
    ap.add_argument("--protocol", choices=PROTOCOLS, default="psplat",
                    help="whose metrics keys the table reads (named in its header)")
    ap.add_argument("--rescore", action="store_true",
                    help="score each job's predictions/ under --protocol when metrics.json lacks its keys")
    ap.add_argument("--variant", choices=sorted(panopticrecon.VARIANTS), default="scannet",
                    help="panopticrecon variant for --rescore")
    args = ap.parse_args(argv)
    try:
        rows = collect(args.multirun_dir)
        if args.rescore:
            print(f"re-scored {rescore(rows, args.protocol, args.variant)} job export(s) under {args.protocol}")
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.over_scenes:
        parts = [scenes_table(c, sc, mean, args.keys, args.protocol)
                 for c, sc, mean in over_scenes(rows, args.keys, args.protocol, SCENE_KEYS + tuple(args.scene_key))]
        md = "\n\n".join(p[0] for p in parts)
        grid = [row for p in parts for row in p[1]]
    else:
        if args.over_seeds:
            rows = aggregate_seeds(rows)
        md, grid = table(rows, args.keys, args.protocol)
    print(md)
    out = Path(args.csv) if args.csv else Path(args.multirun_dir) / "report.csv"
    with open(out, "w", newline="") as f:
        csv.writer(f).writerows(grid)
    print(f"\nCSV: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
