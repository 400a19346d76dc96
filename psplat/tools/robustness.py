"""The room x noise ladder's report: Markdown tables, a PNG plot and per-class counts.

    python -m psplat.tools.robustness RUN_OR_MULTIRUN [...] [--heldout 5,6,7,8,9] [--png ladder.png] [--md out.md]
        [--rescore merge_split_queries=0.7]   # re-render and score with other eval.* values

Reads every job folder under the given paths (`.hydra/config.yaml` + `metrics.json`, as written
by `python train.py -m experiment=robustness ...`), and groups jobs by
(variant, noise kind, room = data.synthetic.seed, noise scale), averaging over the model seeds
(mean ± sample std, n). A *variant* is whatever else the job overrode (e.g. `appearance=affine`).
Rooms listed in --heldout are reported apart: rooms never tuned on.

Per-class figures (TP / FP / FN of thing classes, summed over the runs of a cell) are re-scored
from each job's `predictions/` export with the same PQ code as the run, to show where instances
are lost (FN: missed or split objects; FP: spurious or split segments).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

import yaml

from psplat.eval.config import EvalConfig
from psplat.eval.export import read_export
from psplat.eval.metrics import panoptic_quality
from psplat.predict.fusion import drop_small_segments
from psplat.predict.pipeline import render_frames, score
from psplat.tools.run_folder import load_run

KEYS = (("test/pq", "PQ", 100), ("test/pq_things", "PQ_th", 100), ("test/rq_things", "RQ_th", 100),
        ("test/miou", "mIoU", 100), ("test/mcov", "mCov", 100), ("test/psnr", "PSNR", 1))
# Overrides that place a job on the ladder (the rest name its variant).
LADDER_KEYS = {"data.synthetic.seed": "room", "data.synthetic.noise_scale": "scale",
               "data.synthetic.noise_kind": "kind", "seed": "seed"}
HIDDEN = ("experiment=", "output_dir=", "hydra.", "trainer.num_threads=", "trainer.progress_bar=", "logger=")


def _overrides(job: Path) -> list[str]:
    path = job / ".hydra" / "overrides.yaml"
    return (yaml.safe_load(path.read_text()) or []) if path.is_file() else []


def collect(paths: list[str | Path]) -> list[dict]:
    """One record per finished job: room, scale, kind, seed, variant, metrics, dir."""
    jobs = sorted({p.parent for root in map(Path, paths) for p in root.rglob("metrics.json")})
    if not jobs:
        raise FileNotFoundError(f"no finished jobs (metrics.json) under {[str(p) for p in paths]}")
    out = []
    for job in jobs:
        cfg_path = job / ".hydra" / "config.yaml"
        if not cfg_path.is_file():
            raise FileNotFoundError(f"{job}: metrics.json without .hydra/config.yaml")
        cfg = yaml.safe_load(cfg_path.read_text())
        syn = (cfg.get("data") or {}).get("synthetic") or {}
        variant = [o.lstrip("+") for o in _overrides(job)
                   if o.lstrip("+").split("=")[0] not in LADDER_KEYS and not o.lstrip("+").startswith(HIDDEN)]
        out.append({"room": int(syn.get("seed", 0)), "scale": float(syn.get("noise_scale", 1.0)),
                    "kind": str(syn.get("noise_kind", "all")), "seed": int(cfg.get("seed", 0)),
                    "variant": " ".join(sorted(variant)) or "default",
                    "metrics": json.loads((job / "metrics.json").read_text()), "dir": job})
    return out


def _mean_std(values: list[float]) -> tuple[float, float, int]:
    if not values:
        return float("nan"), float("nan"), 0
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0, len(values)


def cells(records: list[dict]) -> dict[tuple, dict]:
    """(variant, kind, room, scale) -> {key: (mean, std, n)} over the model seeds."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["variant"], r["kind"], r["room"], r["scale"])].append(r)
    return {k: {key: _mean_std([r["metrics"][key] for r in rs if key in r["metrics"]]) for key, _, _ in KEYS}
            | {"_runs": rs} for k, rs in sorted(groups.items())}


def _fmt(mean: float, std: float, n: int, mult: float) -> str:
    if n == 0:
        return "-"
    return f"{mult * mean:.1f}" + (f" ± {mult * std:.1f}" if n > 1 else "")


def cell_table(table: dict[tuple, dict], heldout: set[int]) -> str:
    head = "| variant | noise | room | n | " + " | ".join(h for _, h, _ in KEYS) + " |"
    lines = [head, "|" + "---|" * (4 + len(KEYS))]
    for (variant, kind, room, scale), c in table.items():
        n = max(c[k][2] for k, _, _ in KEYS)
        tag = f"{room}" + (" (held out)" if room in heldout else "")
        lines.append(f"| {variant} | {kind} x{scale:g} | {tag} | {n} | "
                     + " | ".join(_fmt(*c[k], m) for k, _, m in KEYS) + " |")
    return "\n".join(lines)


def summary_table(table: dict[tuple, dict], heldout: set[int]) -> str:
    """Mean over rooms of the per-room means, per (variant, kind, scale) and room set."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for (variant, kind, room, scale), c in table.items():
        groups[(variant, kind, scale, "held out" if room in heldout else "tuned")].append((room, c))
    head = "| variant | noise | rooms | " + " | ".join(h for _, h, _ in KEYS) + " | min PQ (room) |"
    lines = [head, "|" + "---|" * (4 + len(KEYS))]
    for (variant, kind, scale, which), members in sorted(groups.items()):
        vals = []
        for key, _, m in KEYS:
            means = [c[key][0] for _, c in members if c[key][2]]
            vals.append(_fmt(*_mean_std(means), m) if means else "-")
        worst = min(members, key=lambda rc: rc[1]["test/pq"][0])
        rooms = ",".join(str(r) for r, _ in members)
        lines.append(f"| {variant} | {kind} x{scale:g} | {which}: {rooms} | " + " | ".join(vals)
                     + f" | {100 * worst[1]['test/pq'][0]:.1f} ({worst[0]}) |")
    return "\n".join(lines)


def per_class_table(table: dict[tuple, dict]) -> str:
    """Thing classes' TP / FP / FN summed over each cell's runs (re-scored from predictions/)."""
    rows, names = [], None
    for (variant, kind, room, scale), c in table.items():
        counts: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])
        for r in c["_runs"]:
            pred = r["dir"] / "predictions"
            if not pred.is_dir():
                continue
            _, ps, pi, gs, gi, classes = read_export(pred)
            names = classes.names
            pq = panoptic_quality(ps, pi, gs, gi, classes.thing_ids, classes.stuff_ids)
            for cid, pc in pq["per_class"].items():
                if pc["thing"]:
                    for j, k in enumerate(("tp", "fp", "fn")):
                        counts[names[cid]][j] += pc[k]
        if counts:
            cls = " · ".join(f"{n} {t}/{f}/{m}" for n, (t, f, m) in sorted(counts.items()))
            rows.append(f"| {variant} | {kind} x{scale:g} | {room} | {len(c['_runs'])} | {cls} |")
    head = "| variant | noise | room | runs | thing class TP/FP/FN |\n|---|---|---|---|---|"
    return head + "\n" + "\n".join(rows)


def min_segment_table(table: dict[tuple, dict], sizes: list[int]) -> str:
    """PQ / PQ_things of each cell's exports re-scored with small thing segments set to void."""
    import torch

    head = ("| variant | noise | room | " + " | ".join(f"PQ / PQ_th ≥{s}px" for s in [0, *sizes])
            + " |\n|" + "---|" * (4 + len(sizes)))
    rows = []
    for (variant, kind, room, scale), c in table.items():
        per_size: dict[int, list[tuple[float, float]]] = defaultdict(list)
        for r in c["_runs"]:
            pred = r["dir"] / "predictions"
            if not pred.is_dir():
                continue
            _, ps, pi, gs, gi, classes = read_export(pred)
            for size in [0, *sizes]:
                s_, i_ = drop_small_segments(torch.from_numpy(ps).long(), torch.from_numpy(pi).long(),
                                             torch.as_tensor(classes.thing_ids), size)
                pq = panoptic_quality(s_, i_, gs, gi, classes.thing_ids, classes.stuff_ids)
                per_size[size].append((pq["pq"], pq["pq_things"]))
        if per_size:
            cells_ = [f"{100 * statistics.fmean(v[0] for v in per_size[s]):.1f} / "
                      f"{100 * statistics.fmean(v[1] for v in per_size[s]):.1f}" for s in [0, *sizes]]
            rows.append(f"| {variant} | {kind} x{scale:g} | {room} | " + " | ".join(cells_) + " |")
    return head + "\n" + "\n".join(rows)


def rescore(run_dir: str | Path, eval_overrides: dict) -> dict[str, float]:
    """Re-render a finished run's scored frames and score them with `eval.*` overridden.

    For fusion-time rules (e.g. `merge_split_queries`) measured without retraining; the same
    pipeline code as the run's own evaluation (`psplat.predict.pipeline`).
    """
    from omegaconf import OmegaConf

    run = load_run(run_dir)
    saved = run.cfg.get("eval")  # absent in run folders older than conf/eval/
    opts = OmegaConf.to_container(saved, resolve=True) if saved is not None else {}
    opts.update(eval_overrides)
    ecfg = EvalConfig.from_mapping(opts, image_size=run.cfg.data.get("image_size"))
    frames = render_frames(run.module, run.scene, ecfg)
    metrics, _ = score(frames, run.scene, ecfg)
    return metrics


def rescore_table(table: dict[tuple, dict], variants: list[dict]) -> str:
    """PQ / PQ_th / mIoU of every job re-scored under each `eval.*` variant (first: as saved)."""
    names = [" ".join(f"{k}={v}" for k, v in o.items()) or "saved eval" for o in variants]
    head = "| variant | noise | room | seed | " + " | ".join(f"{n}: PQ / PQ_th" for n in names) + " |"
    rows = [head, "|" + "---|" * (4 + len(variants))]
    for (variant, kind, room, scale), c in table.items():
        for r in c["_runs"]:
            vals = []
            for o in variants:
                m = rescore(r["dir"], o)
                vals.append(f"{100 * m['test/pq']:.1f} / {100 * m['test/pq_things']:.1f}")
            rows.append(f"| {variant} | {kind} x{scale:g} | {room} | {r['seed']} | " + " | ".join(vals) + " |")
    return "\n".join(rows)


def _eval_override(text: str) -> dict:
    """'merge_split_queries=0.7,min_segment_frac=0' -> {...} (values parsed as YAML); '' -> {}."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        if "=" not in item:
            raise ValueError(f"--rescore: expected KEY=VALUE (an eval.* key), got '{item}'")
        key, value = item.split("=", 1)
        out[key.removeprefix("eval.")] = yaml.safe_load(value)
    return out


def plot(table: dict[tuple, dict], heldout: set[int], path: str | Path) -> Path:
    """PQ, PQ_things and mIoU against the noise scale, one line per (variant, kind, room)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("test/pq", "PQ"), ("test/pq_things", "PQ things"), ("test/miou", "mIoU"), ("test/mcov", "mCov"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), sharex=True)
    lines: dict[tuple, list] = defaultdict(list)
    for (variant, kind, room, scale), c in table.items():
        lines[(variant, kind, room)].append((scale, c))
    for (variant, kind, room), pts in sorted(lines.items()):
        pts.sort(key=lambda p: p[0])
        label = f"room {room}{' (held out)' if room in heldout else ''}"
        if variant != "default" or kind != "all":
            label += f", {kind}, {variant}"
        for ax, (key, title) in zip(axes, panels):
            xs = [s for s, c in pts if c[key][2]]
            ys = [100 * c[key][0] for _, c in pts if c[key][2]]
            es = [100 * c[key][1] for _, c in pts if c[key][2]]
            ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=label,
                        linestyle="--" if room in heldout else "-")
            ax.set_title(title)
            ax.set_xlabel("noise scale (x default rates)")
            ax.grid(alpha=0.3)
    axes[0].set_ylabel("%")
    axes[-1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Room x noise ladder report (tables + PNG).")
    p.add_argument("paths", nargs="+", help="run or multirun folders (searched for metrics.json)")
    p.add_argument("--heldout", default="", help="comma-separated rooms never tuned on (reported apart)")
    p.add_argument("--png", default=None, help="write the plot here")
    p.add_argument("--md", default=None, help="write the tables here (Markdown)")
    p.add_argument("--per-class", action="store_true", help="add thing-class TP/FP/FN (re-scores exports)")
    p.add_argument("--min-segment-px", default="", help="comma-separated sizes: re-score exports with "
                   "thing segments under that many pixels set to void")
    p.add_argument("--rescore", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                   help="re-render each job and score it with these eval.* values (repeatable; "
                   "compared with the job's saved eval options)")
    args = p.parse_args(argv)
    heldout = {int(r) for r in args.heldout.split(",") if r.strip()}
    try:
        table = cells(collect(args.paths))
    except FileNotFoundError as e:
        print(f"psplat.tools.robustness: error: {e}", file=sys.stderr)
        return 2
    text = ["## Per room and noise level (mean ± std over model seeds)", cell_table(table, heldout),
            "", "## Mean over rooms", summary_table(table, heldout)]
    if args.per_class:
        text += ["", "## Thing classes, TP / FP / FN", per_class_table(table)]
    if args.min_segment_px:
        sizes = [int(v) for v in args.min_segment_px.split(",") if v.strip()]
        text += ["", "## Minimum segment size (re-scored exports)", min_segment_table(table, sizes)]
    if args.rescore:
        variants = [{}] + [_eval_override(t) for t in args.rescore]
        text += ["", "## Re-scored with other eval options", rescore_table(table, variants)]
    out = "\n".join(text) + "\n"
    print(out)
    if args.md:
        Path(args.md).write_text(out)
    if args.png:
        print(f"plot: {plot(table, heldout, args.png)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
