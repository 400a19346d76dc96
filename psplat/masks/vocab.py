"""Vocabularies: the classes a segmenter labels, their thing/stuff kind and their text prompts.

A vocabulary is config (conf/masks/vocab/*.yaml) in one of two forms:

    table: scannet21            # names + thing flags from psplat/masks/tables/<table>.csv
    prompts: {name: [prompt, ...]}   # optional Grounding DINO prompts per class (default [name])

    classes:                    # or an explicit list (a user file has the same schema)
      - {name: wall, thing: false}
      - {name: chair, thing: true, prompts: [chair, office chair]}

A user file (`vocab=file vocab.path=my_classes.yaml|.json`) holds either form, or a scene's own
classes.json ([{id, name, thing}], void first).  Class ids are 1..N in list order; 0 is void.
An empty prompt list means "never prompted" (e.g. ScanNet's catch-all `otherprop`).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from psplat.data.classes import ClassInfo, ClassTable


class VocabularyError(ValueError):
    """A vocabulary (config, user file or classes.json) is malformed or disagrees with the scene."""


@dataclass(frozen=True)
class VocabClass:
    name: str
    thing: bool
    prompts: tuple[str, ...]


@dataclass(frozen=True)
class Vocabulary:
    name: str
    classes: tuple[VocabClass, ...]  # class id = index + 1

    def class_table(self) -> ClassTable:
        return ClassTable((ClassInfo(0, "void", False),
                           *(ClassInfo(i + 1, c.name, c.thing) for i, c in enumerate(self.classes))))

    @property
    def thing_flags(self) -> list[bool]:
        """[N + 1] thing flag per class id (void first)."""
        return [False] + [c.thing for c in self.classes]

    def prompt_list(self) -> list[tuple[str, int]]:
        """(prompt, class id) for every prompt, in class order."""
        return [(p, i + 1) for i, c in enumerate(self.classes) for p in c.prompts]


def read_table(name: str) -> list[dict[str, str]]:
    """Rows of psplat/masks/tables/<name>.csv ('#' lines are provenance comments)."""
    path = resources.files("psplat.masks") / "tables" / f"{name}.csv"
    if not path.is_file():
        raise VocabularyError(f"unknown class table {name!r} (expected psplat/masks/tables/{name}.csv)")
    lines = [line for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]
    return list(csv.DictReader(lines))


def _as_bool(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if str(value).strip().lower() in ("1", "true", "yes"):
        return True
    if str(value).strip().lower() in ("0", "false", "no"):
        return False
    raise VocabularyError(f"{where}: thing must be true/false, got {value!r}")


def _classes_from_items(items: list, where: str, prompts: Mapping[str, Any] | None = None
                        ) -> tuple[VocabClass, ...]:
    prompts = dict(prompts or {})
    out = []
    if items and isinstance(items[0], Mapping) and "id" in items[0]:  # classes.json form
        items = sorted(items, key=lambda d: int(d["id"]))
        ids = [int(d["id"]) for d in items]
        if ids and ids[0] == 0:
            items = items[1:]  # void
            ids = ids[1:]
        if ids != list(range(1, len(ids) + 1)):
            raise VocabularyError(f"{where}: class ids must be 1..N (0 = void), got {ids[:8]}...")
    for k, item in enumerate(items):
        if not isinstance(item, Mapping) or "name" not in item or "thing" not in item:
            raise VocabularyError(f"{where}: class {k + 1} must be a mapping with 'name' and 'thing', "
                                  f"got {item!r}")
        name = str(item["name"]).strip()
        own = item.get("prompts", prompts.pop(name, None))
        own = [str(p).strip().lower() for p in ([name] if own is None else own)]
        if any(not p or "." in p for p in own):
            raise VocabularyError(f"{where}: prompts of class {name!r} must be non-empty and "
                                  f"contain no '.', got {own}")
        out.append(VocabClass(name, _as_bool(item["thing"], f"{where}: class {name!r}"), tuple(own)))
    if prompts:
        raise VocabularyError(f"{where}: prompts given for unknown class(es) {sorted(prompts)}")
    names = [c.name.lower() for c in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise VocabularyError(f"{where}: duplicate class names {dupes}")
    if not out:
        raise VocabularyError(f"{where}: the vocabulary has no classes")
    return tuple(out)


def vocabulary_from_config(cfg: Mapping[str, Any]) -> Vocabulary:
    """cfg: the `vocab` config group (table+prompts, classes, or path to a user file)."""
    name = str(cfg.get("name", "custom"))
    if cfg.get("path"):
        return load_vocabulary_file(cfg["path"])
    if cfg.get("table"):
        rows = read_table(str(cfg["table"]))
        ids = [int(r["id"]) for r in rows]
        if ids != list(range(1, len(ids) + 1)):
            raise VocabularyError(f"class table {cfg['table']}: ids must be 1..N, got {ids}")
        items = [{"name": r["name"], "thing": r["thing"]} for r in rows]
        return Vocabulary(name, _classes_from_items(items, f"vocab {name}", cfg.get("prompts")))
    if cfg.get("classes"):
        return Vocabulary(name, _classes_from_items(list(cfg["classes"]), f"vocab {name}",
                                                    cfg.get("prompts")))
    raise VocabularyError(f"vocab {name}: expected one of the keys 'table', 'classes' or 'path'")


def load_vocabulary_file(path: str | Path) -> Vocabulary:
    """A user vocabulary: YAML or JSON, a class list, {classes: [...]} or a classes.json."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise VocabularyError(f"{path}: vocabulary file not found (vocab.path=...)")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml  # PyYAML comes with hydra-core / omegaconf

            data = yaml.safe_load(text)
    except ValueError as e:
        raise VocabularyError(f"{path}: unreadable vocabulary: {e}") from e
    if isinstance(data, Mapping):
        if "classes" not in data and "table" not in data:
            raise VocabularyError(f"{path}: expected a class list or a mapping with 'classes'")
        data = {"name": path.stem, **data}
        data.pop("path", None)
        return vocabulary_from_config(data)
    if not isinstance(data, list):
        raise VocabularyError(f"{path}: expected a list of {{name, thing[, prompts]}}")
    return Vocabulary(path.stem, _classes_from_items(data, str(path)))


def check_scene_classes(path: Path, vocab: Vocabulary) -> None:
    """An existing classes.json must match the vocabulary id by id (name, case-insensitive, and kind)."""
    existing = ClassTable.load(path)
    wanted = vocab.class_table()
    if existing.num_classes != wanted.num_classes:
        raise VocabularyError(
            f"{path}: the scene's class table has {existing.num_classes - 1} classes but vocabulary "
            f"{vocab.name!r} has {wanted.num_classes - 1}; pick the matching vocab=..., or move "
            "classes.json away if the scene has no ground truth labelled with it")
    for a, b in zip(existing.classes[1:], wanted.classes[1:]):
        if a.name.lower() != b.name.lower() or a.thing != b.thing:
            raise VocabularyError(
                f"{path}: class {a.id} is {a.name!r} (thing={a.thing}) in the scene but {b.name!r} "
                f"(thing={b.thing}) in vocabulary {vocab.name!r}; pick the matching vocab=..., or "
                "move classes.json away if the scene has no ground truth labelled with it")
