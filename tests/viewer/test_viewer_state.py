"""The viewer's buttons without a browser: they call the edit functions and change what renders."""

import copy
import dataclasses
import json
import socket

import numpy as np
import pytest
import torch

from psplat.predict.objects import gaussian_labels, object_table
from psplat.tools.run_folder import load_run


@pytest.fixture()
def viewer(loaded_run):
    pytest.importorskip("viser", reason="the viewer extra is not installed (pip install 'psplat[viewer]')")
    pytest.importorskip("nerfview", reason="the viewer extra is not installed (pip install 'psplat[viewer]')")
    from psplat.tools.view.app import PanopticViewer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = PanopticViewer(dataclasses.replace(loaded_run, module=copy.deepcopy(loaded_run.module)),
                       port=port, host="127.0.0.1")
    yield v
    v.server.stop()


def test_buttons_edit_undo_isolate_and_save(viewer, tmp_path):
    v = viewer
    n0 = v.module.store.num_gaussians
    before = {k: p.detach().clone() for k, p in v.module.store.params.items()}
    target = max(v.objects, key=lambda o: o.count)
    scene = v.scene
    i = scene.train_ids[0]
    args = (scene.c2w[i].numpy(), scene.K[i].numpy(), scene.width, scene.height)
    for mode in ("rgb", "depth", "semantic", "instance", "panoptic"):
        v._set_mode(mode)
        img = v.render_image(*args)
        assert img.shape == (scene.height, scene.width, 3) and img.dtype == np.uint8

    # "Snap labels to image edges": off renders the heads' own argmax, on the run's filter again
    assert v.label_filter_px == 6 and v.module.heads["instance"].filter_radius_px == 6
    v._set_mode("semantic")
    snapped = v.render_image(*args)
    v._set_label_filter(False)
    assert all(getattr(h, "filter_radius_px", None) is None for h in v.module.heads.values())
    plain = v.render_image(*args)
    assert not np.array_equal(plain, snapped)
    v._set_label_filter(True)
    assert np.array_equal(v.render_image(*args), snapped)

    v._isolate(target.id)
    assert v.shown.store.num_gaussians == target.count
    assert set(v.shown_labels.instance.tolist()) == {target.id}
    v._show_all()
    assert v.shown is v.module

    v.set_selected(target.id)
    assert f"object {target.id}: **{target.class_name}**" in v.selection_md.content
    v.edit("remove")
    assert v.module.store.num_gaussians <= n0 - target.count
    assert target.id not in {o.id for o in v.objects}
    v.undo_all()
    assert v.module.store.num_gaussians == n0
    for k, p in v.module.store.params.items():
        assert torch.equal(p, before[k])

    v.set_selected(target.id)
    v.edit("keep")
    assert v.module.store.num_gaussians == target.count
    out = v.save_as(str(tmp_path / "saved"))
    saved = load_run(out)
    assert saved.module.store.num_gaussians == target.count
    assert json.loads((out / "edit.json").read_text())["edits"][0]["op"] == "keep"
    labels = gaussian_labels(saved.module, saved.scene.classes.thing_ids)
    assert [o.id for o in object_table(labels, saved.scene.classes.names)] == [target.id]


def test_missing_viewer_extra_names_the_pip_command(monkeypatch):
    import sys

    from psplat.tools.view.app import require_viewer_extra

    monkeypatch.setitem(sys.modules, "viser", None)  # import viser -> ImportError
    with pytest.raises(SystemExit, match=r"pip install 'psplat\[viewer\]'"):
        require_viewer_extra()


def test_importing_psplat_view_needs_no_extra():
    import subprocess
    import sys

    code = ("import sys; sys.modules['viser'] = None; sys.modules['nerfview'] = None; "
            "import psplat.tools.view, psplat.tools.view.frames, psplat.tools.view.pick, psplat.tools.render, psplat.tools.edit, psplat.tools.export_objects")
    subprocess.run([sys.executable, "-c", code], check=True)
