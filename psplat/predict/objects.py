"""The scene's objects: per-Gaussian panoptic labels and the table of objects they form.

An *object* is a thing instance: instance query q owns the Gaussians whose argmax query is q
and whose own semantic class is a thing class; its id is q + 1 (the id the renders use) and
its class is the thing class its Gaussians vote for (`query_classes`, the same
rule as the renders' `query_class` fusion, psplat/predict/fusion.py).  Stuff Gaussians have object id 0 and are grouped
by class.  The viewer's panel, `psplat.tools.edit` and `psplat.tools.export_objects` all read these labels.

With the evaluation's grouping (`groups`, a `psplat.predict.grouping.QueryGroups`, saved in the run
folder as object_groups.pt), the objects are the grouped columns instead, as the scores count
them: a query over two cabinets is split into two objects (the second one gets a column id
after the queries', Q + 1, ...), and pieces of one object are one, under the id of its lowest
column.  Render with `object_maps` to get the same ids per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from psplat.predict.fusion import query_classes
from psplat.predict.grouping import columns_to_objects, grouped_instance_head


@dataclass
class GaussianLabels:
    semantic: Tensor  # [N] long class id (1..C-1) of each Gaussian
    instance: Tensor  # [N] long object id (query + 1) for thing Gaussians, 0 for stuff
    instance_probs: Tensor  # [N, Q] soft query assignment (rows sum to 1)
    query_class: Tensor  # [Q] long thing class of each query

    @property
    def num_gaussians(self) -> int:
        return int(self.semantic.shape[0])


@dataclass(frozen=True)
class SceneObject:
    id: int  # object id as rendered (query + 1)
    class_id: int
    class_name: str
    count: int  # Gaussians labelled with it


def has_labels(module) -> bool:
    return "semantic" in module.heads and "instance" in module.heads


@torch.no_grad()
def gaussian_labels(module, thing_ids: list[int], groups=None) -> GaussianLabels:
    """Labels of every Gaussian of a panoptic module (head=panoptic); with `groups`, objects
    are the grouped columns (module docstring): a Gaussian's object is the group of its argmax
    column (as the evaluation maps rendered pixels), and instance_probs has one column per
    column id, a joined object's mass summed into its id's column."""
    if not has_labels(module):
        raise ValueError("this run has no panoptic heads (head=none): there are no objects to label")
    with grouped_instance_head(module, groups):
        sem_head, ins_head = module.heads["semantic"], module.heads["instance"]
        params = module.params
        geom = module.base.activate(params)
        things = torch.as_tensor(thing_ids, device=geom.means.device, dtype=torch.long)
        semantic = sem_head.gaussian_labels(params, geom)["semantic_class"].long()
        probs = ins_head.gaussian_instance_labels(geom.means, params["ins_feat"])
        q_class = query_classes(sem_head, ins_head, params, geom, things)
    column = probs.argmax(-1)
    if groups is not None:  # joined columns: their mass goes to the group's (lowest) column
        merged_to = groups.merged_to.to(probs.device)
        probs = torch.zeros_like(probs).index_add_(1, merged_to, probs)
        column = merged_to[column]
    is_thing = torch.isin(semantic, things)
    instance = torch.where(is_thing, column + 1, torch.zeros_like(semantic))
    return GaussianLabels(semantic, instance, probs, q_class)


def object_table(labels: GaussianLabels, class_names: list[str]) -> list[SceneObject]:
    """Objects with at least one Gaussian, by id."""
    ids, counts = torch.unique(labels.instance[labels.instance > 0], return_counts=True)
    return [SceneObject(int(i), int(labels.query_class[i - 1]), class_names[int(labels.query_class[i - 1])],
                        int(n)) for i, n in zip(ids.tolist(), counts.tolist())]


def class_counts(labels: GaussianLabels) -> dict[int, int]:
    """Gaussians per semantic class id."""
    ids, counts = torch.unique(labels.semantic, return_counts=True)
    return dict(zip(ids.tolist(), counts.tolist()))


def parse_targets(spec, class_names: list[str]) -> tuple[set[int], set[int]]:
    """'3,5,chair' / [3, 'chair'] -> (object ids, class ids); unknown names are an error."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    lowered = {n.lower(): i for i, n in enumerate(class_names)}
    ids, classes = set(), set()
    for item in items:
        item = str(item).strip()
        if not item:
            continue
        if item.lstrip("-").isdigit():
            ids.add(int(item))
        elif item.lower() in lowered:
            classes.add(lowered[item.lower()])
        else:
            raise ValueError(f"'{item}' is neither an object id nor a class name; classes: {class_names}")
    return ids, classes


def select(labels: GaussianLabels, ids: set[int], classes: set[int]) -> Tensor:
    """bool [N]: Gaussians of the given objects, and of the given classes (a thing class also
    takes every object voted to that class)."""
    mask = torch.zeros(labels.num_gaussians, dtype=torch.bool, device=labels.semantic.device)
    for i in ids:
        mask |= labels.instance == i
    for c in classes:
        mask |= labels.semantic == c
        q_of_c = torch.nonzero(labels.query_class == c).squeeze(1) + 1
        mask |= torch.isin(labels.instance, q_of_c)
    return mask


@torch.no_grad()
def object_maps(module, view: dict, groups=None, heads=("semantic", "instance")) -> dict:
    """module.render(view) with the instance head grouped as `groups` says: instance_probs
    [H, W, Q + S] over the grouped columns; map fused column ids through `groups.merged_to`
    (`to_object_ids`) to get the object ids of `gaussian_labels(..., groups)`."""
    with grouped_instance_head(module, groups):
        return module.render(view, heads=heads)


def to_object_ids(instance: Tensor, groups=None) -> Tensor:
    """[H, W] rendered column ids (0 = none) -> object ids (joined columns take their group's)."""
    return instance if groups is None else columns_to_objects(instance, groups.merged_to)
