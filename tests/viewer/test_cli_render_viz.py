"""The command lines (edit, export, render), the camera paths, and the captioned panels."""

import json

import numpy as np
import pytest
import torch

from psplat.core.viz import PANOPTIC_PANEL_CAPTIONS, caption_row, class_legend, label_colors
from psplat.predict.objects import gaussian_labels, object_table
from psplat.tools.render import axes_meeting_point, look_at, orbit_path, render_video
from psplat.tools.run_folder import load_run


def test_edit_cli_writes_a_run_folder_that_loads_and_re_scores(trained_run, loaded_run, tmp_path):
    from psplat.eval.cli import main as eval_main
    from psplat.tools.edit import main as edit_main

    labels = gaussian_labels(loaded_run.module, loaded_run.scene.classes.thing_ids)
    biggest = max(object_table(labels, loaded_run.scene.classes.names), key=lambda o: o.count)
    out = edit_main([str(trained_run), f"remove={biggest.id}", f"out={tmp_path / 'edited'}"])
    note = json.loads((out / "edit.json").read_text())
    assert note["edits"][0]["objects"] == [biggest.id]
    edited = load_run(out)
    assert edited.module.store.num_gaussians == note["edits"][0]["gaussians_after"]
    assert edited.module.store.num_gaussians <= loaded_run.module.store.num_gaussians - biggest.count
    left = gaussian_labels(edited.module, edited.scene.classes.thing_ids)
    assert not bool((left.instance == biggest.id).any())
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["gaussians/count"] == edited.module.store.num_gaussians and "test/pq" in metrics
    assert eval_main([str(out / "predictions")]) in (0, None)


def test_edit_cli_rejects_unknown_targets(trained_run, tmp_path):
    from psplat.tools.edit import main as edit_main

    with pytest.raises(ValueError, match="neither an object id nor a class name"):
        edit_main([str(trained_run), "remove=unicorn", f"out={tmp_path / 'x'}", "eval=false"])
    with pytest.raises(SystemExit, match="unknown option"):
        edit_main([str(trained_run), "delete=3", f"out={tmp_path / 'x'}"])


def test_export_cli(trained_run, tmp_path):
    from psplat.tools.export_objects import main as export_main

    export_main([str(trained_run), str(tmp_path / "objects")])
    entries = json.loads((tmp_path / "objects" / "objects.json").read_text())
    assert all((tmp_path / "objects" / e["file"]).is_file() for e in entries)


def test_look_at_and_the_orbit_face_the_target():
    up = torch.tensor([0.0, 0.0, 1.0])
    c2w = look_at(torch.tensor([2.0, 0.0, 1.0]), torch.tensor([0.0, 0.0, 1.0]), up)
    R = c2w[:3, :3]
    torch.testing.assert_close(R.T @ R, torch.eye(3), atol=1e-6, rtol=0)
    assert torch.det(R) > 0
    torch.testing.assert_close(R[:, 2], torch.tensor([-1.0, 0.0, 0.0]))  # z looks at the target
    assert float(R[:, 1] @ up) < -0.99  # y (image down) points down
    # planted: cameras on a circle looking at (1, 2, 0.5) -> the meeting point and the orbit's target
    target = torch.tensor([1.0, 2.0, 0.5])
    eyes = [target + torch.tensor([np.cos(a) * 3, np.sin(a) * 3, 0.4]) for a in np.linspace(0, 5, 7)]
    cams = torch.stack([look_at(e.float(), target, up) for e in eyes])
    torch.testing.assert_close(axes_meeting_point(cams), target, atol=1e-4, rtol=0)
    orbit = orbit_path(cams, 12)
    for c in orbit:
        to_target = (target - c[:3, 3]) / (target - c[:3, 3]).norm()
        assert float(c[:3, 2] @ to_target) > 0.999


def test_render_video_writes_captioned_side_by_side_frames(loaded_run, tmp_path):
    pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is in the viewer extra")
    scene = loaded_run.scene
    poses = torch.stack([scene.c2w[i] for i in scene.train_ids[:3]]).numpy()
    path_file = tmp_path / "path.json"
    path_file.write_text(json.dumps(poses.tolist()))
    for spec, n in (("orbit", 4), (str(path_file), 3)):
        out = render_video(loaded_run, spec, tmp_path / f"v{n}.mp4", num_frames=4, fps=4)
        frames = np.stack(list(_read(out)))
        assert frames.shape[0] == n
        assert frames.shape[2] >= 3 * scene.width  # RGB | semantic | instance
        assert frames.shape[1] > scene.height  # + captions and legend
        assert frames[:, 30:30 + scene.height].std() > 5  # a picture, not a blank


def _read(path):
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    for raw in gen:
        yield np.frombuffer(raw, np.uint8).reshape(h, w, 3)


def test_captions_and_legend():
    tiles = [np.full((10, 60, 3), v, np.uint8) for v in (0, 100)]
    row = caption_row(tiles, ["render", "RGB"])
    assert row.shape == (30, 120, 3)
    np.testing.assert_array_equal(row[20:, 60:], tiles[1])  # tiles untouched under their captions
    assert row[:20, :60].max() > 200  # white caption text
    with pytest.raises(ValueError, match="captions"):
        caption_row(tiles, ["one"])
    names = ["void", "wall", "floor", "chair"]
    legend = class_legend(names, 300)
    colors = label_colors(len(names))
    for k in range(1, len(names)):  # each class's swatch in its colour, in order
        np.testing.assert_array_equal(legend[8, (k - 1) * 96 + 6], colors[k])


def test_run_panels_carry_captions_and_legend(trained_run, loaded_run):
    import cv2

    h, w = loaded_run.scene.height, loaded_run.scene.width
    panels = sorted((trained_run / "panels").glob("*.png"))
    renders = sorted((trained_run / "renders").glob("*.png"))
    assert panels and renders
    panel = cv2.imread(str(panels[0]))
    assert panel.shape[1] == len(PANOPTIC_PANEL_CAPTIONS) * w
    assert panel.shape[0] > h + 20  # caption strip + tiles + legend
    render = cv2.imread(str(renders[0]))
    assert render.shape[1] == 7 * w and render.shape[0] > h + 20
