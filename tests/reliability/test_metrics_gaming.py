"""test/pq cannot be gamed by predicting one class everywhere; test/pq_pl stays equal to
Panoptic Lifting's public rule (checked against an independent re-statement of their code)."""

from __future__ import annotations

import numpy as np
import pytest

from psplat.data.scene_reader import load_ground_truth, load_scene
from psplat.eval import evaluate_panoptic
from psplat.eval.cli import main as eval_main
from psplat.eval.export import read_export, write_export
from tests.reliability.pl_reference import pl_panoptic_quality


@pytest.fixture(scope="module")
def embedded_gt(tmp_path_factory):
    """GT of the test frames of a small embedded (synthetic) scene: (names, sem, inst, classes)."""
    from psplat.data.synthetic import ensure_synthetic_scene

    root = ensure_synthetic_scene(tmp_path_factory.mktemp("syn"), width=64, height=48, num_frames=15)
    scene = load_scene(root)
    names = [scene.frame_names[i] for i in scene.test_ids]
    sem, inst = load_ground_truth(root, names)
    return names, sem.numpy(), inst.numpy(), scene.classes


def _check_against_pl(ps, pi, gs, gi, classes, metrics):
    ref = pl_panoptic_quality(ps, pi, gs, gi, classes.thing_ids, classes.stuff_ids)
    for k in ("pq", "sq", "rq"):
        assert metrics[f"{k}_pl"] == pytest.approx(ref[k], abs=1e-12)


def test_constant_class_prediction_scores_low_on_pq_and_pl_matches(tmp_path, embedded_gt):
    names, gs, gi, classes = embedded_gt
    for c in range(1, classes.num_classes):
        if not (gs == c).any():
            continue
        ps, pi = np.full_like(gs, c), np.full_like(gi, 1 if classes.is_thing(c) else 0)
        export = write_export(tmp_path / f"const_{c}", names, ps, pi, gs, gi, classes)
        m = evaluate_panoptic(*read_export(export)[1:])
        assert m["pq"] < 0.2, (classes.names[c], m["pq"])
        _check_against_pl(ps, pi, gs, gi, classes, m)


def test_pl_rule_matches_reference_on_perturbed_exports(embedded_gt):
    names, gs, gi, classes = embedded_gt
    rng = np.random.default_rng(0)
    for trial in range(4):
        ps, pi = gs.copy(), gi.copy()
        # Planted errors: some pixels to random classes (some tiny, so the 0.5% rule bites),
        # a relabelled instance, a block of predicted void, a class replaced by another.
        noise = rng.random(gs.shape) < 0.02 * (trial + 1)
        ps[noise] = rng.integers(0, classes.num_classes, noise.sum())
        pi[gi == np.unique(gi)[-1]] = 999
        ps[:, : 4 * trial] = 0
        if trial == 3:
            ps[ps == 1] = 2
        m = evaluate_panoptic(ps, pi, gs, gi, classes)
        _check_against_pl(ps, pi, gs, gi, classes, m)


def test_eval_cli_names_file_and_frame_for_a_class_id_outside_the_table(tmp_path, embedded_gt, capsys):
    names, gs, gi, classes = embedded_gt
    ps = gs.copy()
    ps[1, 0, 0] = classes.num_classes + 3
    export = write_export(tmp_path / "bad", names, ps, gi, gs, gi, classes)
    assert eval_main([str(export)]) == 2
    err = capsys.readouterr().err
    assert str(export / "pred_semantics" / f"{names[1]}.png") in err and f"frame '{names[1]}'" in err
