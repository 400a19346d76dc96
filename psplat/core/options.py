"""A config group read into a dataclass with no defaults of its own (the group's yaml is the one
place its values live): every key the yaml must set, no key the dataclass does not know."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, Mapping


def check_keys(cls, opts: Mapping[str, Any], group: str, yaml: str) -> list[str]:
    """-> the dataclass's field names; a ValueError names unknown or missing keys of `group`
    (e.g. "mask_repair", "head=panoptic") and the yaml that sets them."""
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(opts) - set(names))
    if unknown:
        raise ValueError(f"unknown {group} option(s) {unknown}; known: {names} ({yaml})")
    missing = [n for n in names if n not in opts]
    if missing:
        raise ValueError(f"{group} is missing {missing} ({yaml} sets every key)")
    return names
