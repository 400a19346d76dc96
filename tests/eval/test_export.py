"""Export round trip, read errors, and the re-evaluation CLI on a tiny export."""

import json

import cv2
import numpy as np
import pytest

from psplat.data.classes import ClassInfo, ClassTable
from psplat.eval import format_metric_table, read_export, write_export
from psplat.eval.cli import main

CLASSES = ClassTable((ClassInfo(0, "void", False), ClassInfo(1, "chair", True),
                      ClassInfo(2, "table", True), ClassInfo(3, "wall", False)))


def tiny_scene():
    """2 frames x 1x4 px: GT chair instance 300 on px 0-1 of both frames, wall on px 2-3.

    The prediction gets semantics right but the chair's id changes 300 -> 65535 between frames.
    """
    gs = np.array([[[1, 1, 3, 3]], [[1, 1, 3, 3]]])
    gi = np.array([[[300, 300, 0, 0]], [[300, 300, 0, 0]]])
    pi = np.array([[[300, 300, 0, 0]], [[65535, 65535, 0, 0]]])
    return ["frame_000", "frame_010"], gs.copy(), pi, gs, gi


def test_round_trip_keeps_uint16_ids(tmp_path):
    names, ps, pi, gs, gi = tiny_scene()
    write_export(tmp_path, names, ps, pi, gs, gi, CLASSES)
    png = cv2.imread(str(tmp_path / "pred_instance" / "frame_010.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and png.max() == 65535
    assert json.loads((tmp_path / "splits.json").read_text()) == {"test": names}
    names2, ps2, pi2, gs2, gi2, classes2 = read_export(tmp_path)
    assert names2 == names and classes2 == CLASSES
    for a, b in ((ps, ps2), (pi, pi2), (gs, gs2), (gi, gi2)):
        np.testing.assert_array_equal(a, b)


def test_write_rejects_bad_input(tmp_path):
    names, ps, pi, gs, gi = tiny_scene()
    with pytest.raises(ValueError, match="uint16"):
        write_export(tmp_path, names, ps, pi + 70000, gs, gi, CLASSES)
    with pytest.raises(ValueError, match="frame names"):
        write_export(tmp_path, names[:1], ps, pi, gs, gi, CLASSES)
    with pytest.raises(ValueError, match="invalid frame name"):
        write_export(tmp_path, ["a/b", "c"], ps, pi, gs, gi, CLASSES)


def test_read_errors_name_file_and_frame(tmp_path):
    names, ps, pi, gs, gi = tiny_scene()
    write_export(tmp_path, names, ps, pi, gs, gi, CLASSES)
    cv2.imwrite(str(tmp_path / "gt_instance" / "frame_010.png"), np.zeros((2, 4), np.uint16))
    with pytest.raises(ValueError, match=r"frame_010.*differ in shape"):
        read_export(tmp_path)
    (tmp_path / "gt_instance" / "frame_010.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"gt_instance/frame_010\.png.*frame_010"):
        read_export(tmp_path)
    (tmp_path / "splits.json").unlink()
    with pytest.raises(FileNotFoundError, match="splits.json"):
        read_export(tmp_path)


def test_cli_re_evaluates_export(tmp_path, capsys):
    names, ps, pi, gs, gi = tiny_scene()
    write_export(tmp_path / "exp", names, ps, pi, gs, gi, CLASSES)
    assert main([str(tmp_path / "exp"), "--json", str(tmp_path / "m.json")]) == 0
    m = json.loads((tmp_path / "m.json").read_text())["metrics"]
    # Chair: predicted segments (1,300), (1,65535) of 2 px vs GT (1,300) of 4 px -> IoU 0.5 each,
    # no TP; FP 2, FN 1 -> PQ 0.  Wall: perfect -> PQ 1.  PQ = 0.5, SQ = 0.5, RQ = 0.5.
    # Semantics perfect -> mIoU = mAcc = 1.  Coverage: GT 300 ties between ids 300 and 65535
    # (2 px each), smallest id 300 wins -> IoU 2/4 -> mCov = mWCov = 0.5.
    assert m["pq"] == pytest.approx(0.5) and m["pq_things"] == 0.0 and m["pq_stuff"] == 1.0
    assert (m["miou"], m["macc"], m["mcov"], m["mwcov"]) == pytest.approx((1, 1, 0.5, 0.5))
    out = capsys.readouterr().out
    assert "| exp " in out and "50.00" in out and "100.00" in out


def test_cli_reports_missing_export(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2
    assert "export directory not found" in capsys.readouterr().err


def test_metric_table_format():
    t = format_metric_table({"renders": {"pq": 0.5, "sq": 0.61234, "miou": 1.0},
                             "pseudo masks": {"pq": 0.123456}}, keys=("pq", "sq", "miou"))
    lines = t.splitlines()
    assert [c.strip() for c in lines[0].strip("|").split("|")] == ["", "PQ", "SQ", "mIoU"]
    assert [c.strip() for c in lines[2].strip("|").split("|")] == ["renders", "50.00", "61.23", "100.00"]
    assert [c.strip() for c in lines[3].strip("|").split("|")] == ["pseudo masks", "12.35", "-", "-"]
