"""Vocabularies from config, user files and classes.json; the scene check."""

import json

import pytest

from psplat.data.classes import ClassInfo, ClassTable
from psplat.masks.cli import compose_config
from psplat.masks.vocab import VocabularyError, check_scene_classes, load_vocabulary_file, vocabulary_from_config


def test_scannet21_from_the_table_with_prompts():
    vocab = vocabulary_from_config(compose_config(["scene=x", "vocab=scannet21"]).vocab)
    table = vocab.class_table()
    assert table.num_classes == 22 and table.names[:3] == ["void", "wall", "floor"]
    prompts = dict(vocab.prompt_list())
    assert prompts["refrigerator"] == 14 and prompts["tv"] == 15 and prompts["shelf"] == 11
    assert "otherprop" not in prompts and "refridgerator" not in prompts


def test_scannetpp_list():
    vocab = vocabulary_from_config(compose_config(["scene=x", "vocab=scannetpp"]).vocab)
    assert len(vocab.classes) == 100
    stuff = [c.name for c in vocab.classes if not c.thing]
    assert stuff == ["wall", "ceiling", "floor", "shower wall", "kitchen counter", "electrical duct",
                     "papers"]


def test_user_yaml_json_and_classes_json(tmp_path):
    (tmp_path / "v.yaml").write_text("- {name: Wall, thing: false}\n"
                                     "- {name: chair, thing: true, prompts: [chair, Office Chair]}\n")
    vocab = load_vocabulary_file(tmp_path / "v.yaml")
    assert vocab.prompt_list() == [("wall", 1), ("chair", 2), ("office chair", 2)]
    (tmp_path / "v.json").write_text(json.dumps({"classes": [{"name": "floor", "thing": 0}]}))
    assert load_vocabulary_file(tmp_path / "v.json").class_table().names == ["void", "floor"]
    table = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "rug", False), ClassInfo(2, "box", True)))
    table.save(tmp_path / "classes.json")
    vocab = vocabulary_from_config({"name": "file", "path": str(tmp_path / "classes.json")})
    assert vocab.class_table() == table


@pytest.mark.parametrize("text, match", [
    ("- {name: a, thing: maybe}", "thing must be"),
    ("- {name: a, thing: true}\n- {name: A, thing: false}", "duplicate"),
    ("- {name: a}", "'name' and 'thing'"),
    ("- {name: a, thing: true, prompts: ['a.b']}", "contain no"),
    ("{other: 1}", "expected a class list"),
])
def test_bad_user_files(tmp_path, text, match):
    path = tmp_path / "v.yaml"
    path.write_text(text)
    with pytest.raises(VocabularyError, match=match):
        load_vocabulary_file(path)


def test_prompts_for_unknown_class():
    with pytest.raises(VocabularyError, match="unknown class"):
        vocabulary_from_config({"name": "t", "table": "scannet21", "prompts": {"sofaa": ["sofa"]}})


def test_scene_classes_must_match(tmp_path):
    vocab = vocabulary_from_config({"name": "t", "classes": [{"name": "wall", "thing": False},
                                                             {"name": "chair", "thing": True}]})
    path = tmp_path / "classes.json"
    ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "WALL", False), ClassInfo(2, "chair", True))
               ).save(path)
    check_scene_classes(path, vocab)  # case does not matter
    ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False), ClassInfo(2, "chair", False))
               ).save(path)
    with pytest.raises(VocabularyError, match=r"class 2 is 'chair' \(thing=False\)"):
        check_scene_classes(path, vocab)
    ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "wall", False))).save(path)
    with pytest.raises(VocabularyError, match="has 1 classes but vocabulary 't' has 2"):
        check_scene_classes(path, vocab)
