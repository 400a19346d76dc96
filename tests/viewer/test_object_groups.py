"""The evaluation's grouping of queries into objects carried into psplat.predict.objects, the renders,
edit, export and the run folder: a planted split (half a query's Gaussians moved to a new
column) and a planted join (query b joined to query a) on the shared short run."""

import copy
import json

import pytest
import torch

from psplat.predict.grouping import QueryGroups, QuerySplit
from psplat.predict.objects import gaussian_labels, object_table
from psplat.tools.edit import edit_mask, keep_gaussians, write_edited_run
from psplat.tools.export_objects import export_objects
from psplat.tools.run_folder import load_run
from psplat.tools.view.frames import camera_view, render_labels


def _thing_queries(labels):
    """Queries by their thing-Gaussian count, largest first."""
    ids, counts = torch.unique(labels.instance[labels.instance > 0], return_counts=True)
    return [int(i) - 1 for i, _ in sorted(zip(ids.tolist(), counts.tolist()), key=lambda t: -t[1])]


@pytest.fixture(scope="module")
def planted(loaded_run):
    """(plain labels, groups, q0 split, moved rows, a, b joined, new column id)."""
    module, classes = loaded_run.module, loaded_run.scene.classes
    plain = gaussian_labels(module, classes.thing_ids)
    queries = _thing_queries(plain)
    assert len(queries) >= 3, "the short run must learn at least three objects"
    q0, a, b = queries[0], *sorted(queries[1:3])
    source = plain.instance_probs.argmax(-1).cpu()
    means = module.base.activate(module.params).means.detach().cpu()
    members = (source == q0).nonzero().flatten()
    moved = members[means[members, 0] > means[members, 0].median()]
    q = int(plain.query_class.shape[0])
    owner = torch.full_like(source, -1)
    owner[moved] = q
    merged_to = torch.arange(q + 1)
    merged_to[b] = a
    groups = QueryGroups(QuerySplit(owner, source, torch.cat([torch.arange(q), torch.tensor([q0])])), merged_to)
    return plain, groups, q0, moved, a, b, q


def test_labels_follow_the_planted_split_and_join(loaded_run, planted):
    plain, groups, q0, moved, a, b, q = planted
    got = gaussian_labels(loaded_run.module, loaded_run.scene.classes.thing_ids, groups)
    thing = plain.instance > 0
    expected = plain.instance.clone()
    expected[moved[thing[moved]]] = q + 1  # the moved half is the new column's object
    expected[expected == b + 1] = a + 1  # b's Gaussians are object a
    assert torch.equal(got.instance, expected)
    assert got.query_class.shape[0] == q + 1
    ids = {o.id for o in object_table(got, loaded_run.scene.classes.names)}
    assert q + 1 in ids and a + 1 in ids and b + 1 not in ids and q0 + 1 in ids
    # the joined object's probability is the sum of its columns'
    assert torch.allclose(got.instance_probs[:, a], plain.instance_probs[:, a] + plain.instance_probs[:, b])


def test_renders_use_the_grouped_object_ids(loaded_run, planted):
    plain, groups, q0, moved, a, b, q = planted
    scene, module = loaded_run.scene, loaded_run.module
    got = gaussian_labels(module, scene.classes.thing_ids, groups)
    table = {o.id for o in object_table(got, scene.classes.names)}
    seen_new = False
    for i in scene.test_ids[:4]:
        view = camera_view(scene.c2w[i], scene.K[i], scene.width, scene.height)
        before = render_labels(module, view, "instance", plain.query_class, scene.classes.thing_ids)["object"]
        after = render_labels(module, view, "instance", got.query_class, scene.classes.thing_ids, groups)["object"]
        present = set(torch.unique(after).tolist()) - {0}
        assert present <= table and b + 1 not in present
        # pixels of b are a's now, except where q0's moved half (a new column) now wins
        was_b = (before == b + 1) & (after != q + 1) & (after != q0 + 1)
        assert bool((after[was_b] == a + 1).all())
        seen_new |= q + 1 in present
    assert seen_new, "the moved half of the largest object is seen in a held-out view"


def test_groups_file_round_trip_and_stale_file(tmp_path, planted, loaded_run):
    _, groups, *_ = planted
    n, q = loaded_run.module.store.num_gaussians, loaded_run.module.heads["instance"].num_queries
    path = tmp_path / QueryGroups.FILE
    groups.save(path, n, q)
    back = QueryGroups.load(path, n, q)
    assert torch.equal(back.merged_to, groups.merged_to) and torch.equal(back.split.owner, groups.split.owner)
    with pytest.raises(ValueError, match="object_groups.pt.*checkpoint has"):
        QueryGroups.load(path, n - 1, q)


def test_the_evaluation_writes_its_grouping(trained_run, loaded_run):
    # the short run's evaluation ran with the default eval.gaussian_grouping
    assert (trained_run / QueryGroups.FILE).is_file()
    assert loaded_run.groups is not None


def test_edit_and_export_keep_the_grouped_ids(tmp_path, loaded_run, planted):
    plain, groups, q0, moved, a, b, q = planted
    run = copy.copy(loaded_run)
    run.module = copy.deepcopy(loaded_run.module)
    classes = run.scene.classes
    labels = gaussian_labels(run.module, classes.thing_ids, groups)
    mask, note = edit_mask(run.module, classes.thing_ids, classes.names, remove=str(q + 1), floaters=False,
                           groups=groups)
    assert torch.equal(mask, labels.instance != q + 1)
    keep_gaussians(run.module, mask)
    run.groups = groups.subset(mask)
    out = write_edited_run(run, tmp_path / "edited", [note], evaluate=False)
    back = load_run(out)
    assert back.groups is not None and torch.equal(back.groups.merged_to, groups.merged_to)
    left = gaussian_labels(back.module, classes.thing_ids, back.groups)
    assert torch.equal(left.instance, labels.instance[mask].to(left.instance.device))
    entries = export_objects(back.module, classes, tmp_path / "objects", back.groups)
    files = {e["id"] for e in entries if e["id"]}
    assert files == {o.id for o in object_table(left, classes.names)}
    assert q + 1 not in files and b + 1 not in files and a + 1 in files
    assert json.loads((tmp_path / "objects" / "objects.json").read_text())[0]["file"].startswith("object_")


def test_an_evaluation_without_grouping_removes_the_file(tmp_path, loaded_run, planted):
    from psplat.eval import EvalConfig
    from psplat.predict.pipeline import evaluate_run

    _, groups, *_ = planted
    module = loaded_run.module
    groups.save(tmp_path / QueryGroups.FILE, module.store.num_gaussians, module.heads["instance"].num_queries)
    evaluate_run(module, loaded_run.scene, tmp_path,
                 EvalConfig(gaussian_grouping=None, merge_split_queries=None, panel_frames=0))
    assert not (tmp_path / QueryGroups.FILE).exists()
    # a given grouping is used and written as it is
    evaluate_run(module, loaded_run.scene, tmp_path,
                 EvalConfig(gaussian_grouping=None, merge_split_queries=None, panel_frames=0), groups)
    back = QueryGroups.load(tmp_path / QueryGroups.FILE, module.store.num_gaussians,
                            module.heads["instance"].num_queries)
    assert torch.equal(back.split.owner, groups.split.owner)
