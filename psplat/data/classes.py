"""Class table: the open-vocabulary label set a scene's masks were made with.

Id 0 is always void (unlabelled).  Stored as `classes.json` beside the scene:
    [{"id": 0, "name": "void", "thing": false}, {"id": 1, "name": "wall", "thing": false}, ...]
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ClassInfo:
    id: int
    name: str
    thing: bool


@dataclass(frozen=True)
class ClassTable:
    classes: tuple[ClassInfo, ...]

    def __post_init__(self):
        ids = [c.id for c in self.classes]
        if ids != list(range(len(ids))):
            raise ValueError(f"class ids must be 0..{len(ids) - 1} in order, got {ids}")
        if self.classes[0].name != "void" or self.classes[0].thing:
            raise ValueError("class 0 must be the non-thing 'void' class")

    @property
    def num_classes(self) -> int:
        """Number of classes including void (logits are predicted for ids 1..num_classes-1)."""
        return len(self.classes)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.classes]

    @property
    def thing_ids(self) -> list[int]:
        return [c.id for c in self.classes if c.thing]

    @property
    def stuff_ids(self) -> list[int]:
        return [c.id for c in self.classes if not c.thing and c.id != 0]

    def is_thing(self, class_id: int) -> bool:
        return self.classes[class_id].thing

    def to_json(self) -> list[dict]:
        return [{"id": c.id, "name": c.name, "thing": c.thing} for c in self.classes]

    @staticmethod
    def from_json(items: list[dict]) -> "ClassTable":
        items = sorted(items, key=lambda d: int(d["id"]))
        for d in items:  # bool("false") is True: only a JSON true/false is a thing flag
            if not isinstance(d["thing"], bool):
                raise TypeError(f"class {d['id']} ({d.get('name')!r}): \"thing\" must be a JSON boolean "
                                f"true/false, got {d['thing']!r}")
        return ClassTable(tuple(ClassInfo(int(d["id"]), str(d["name"]), bool(d["thing"])) for d in items))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))

    @staticmethod
    def load(path: str | Path) -> "ClassTable":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"class table not found: {path} (expected a classes.json list of "
                                    "{id, name, thing})")
        try:
            return ClassTable.from_json(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: malformed class table: {e}") from e
