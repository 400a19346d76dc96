"""`python -m psplat.tools.view <run folder or checkpoint> [--port 8080] [--host 0.0.0.0] [--res 256]`

A viser server with nerfview's camera/render loop (the stack of gsplat's viewer): open
http://localhost:8080 (over SSH: `ssh -L 8080:localhost:8080 <host>`).  The scene renders with
the run's own rasterizer (torch on CPU, gsplat on CUDA); nerfview lowers the resolution while
the camera moves, the "Viewer Res" slider caps it (default 256 px so a CPU stays interactive).

Panels: render mode and overlay opacity, the selection, objects (show / hide / isolate each,
colour swatch = its instance colour), classes (show / hide, swatch = the semantic legend),
edits (remove / keep the selection, undo all, save as a new run folder), training views.
Click on the image selects the object of the Gaussian that contributes most there (pick.py).
"""

from __future__ import annotations

import argparse
import copy
import logging
import threading
import time
import traceback
from pathlib import Path

import numpy as np
import torch

from psplat.core.cameras import Camera
from psplat.core.viz import label_colors
from psplat.heads.label_filter import DEFAULT_RADIUS_PX
from psplat.predict.objects import GaussianLabels, gaussian_labels, has_labels, object_table
from psplat.tools.edit import edit_run, keep_gaussians, write_edited_run
from psplat.tools.run_folder import load_run
from psplat.tools.view.frames import MODES, camera_view, colorize, render_labels
from psplat.tools.view.pick import pick_object

log = logging.getLogger("psplat.tools.view")
DEFAULT_RES = 256


def require_viewer_extra():
    try:
        import nerfview  # noqa: F401
        import viser  # noqa: F401
    except ImportError as e:
        raise SystemExit(f"the viewer needs its extra ({e.name} is missing): pip install 'psplat[viewer]'") from e


def subset_labels(labels: GaussianLabels, keep: torch.Tensor) -> GaussianLabels:
    return GaussianLabels(labels.semantic[keep], labels.instance[keep], labels.instance_probs[keep],
                          labels.query_class)


def c2w_to_viser(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[4, 4] OpenCV camera-to-world -> (wxyz, position): viser's camera uses OpenCV axes too."""
    import viser.transforms as vt

    return vt.SO3.from_matrix(c2w[:3, :3]).wxyz, c2w[:3, 3]


class PanopticViewer:
    """State (the edited module, labels, visibility, selection) and the viser GUI around it."""

    def __init__(self, run, port: int = 8080, host: str = "0.0.0.0", resolution: int = DEFAULT_RES):
        require_viewer_extra()
        import nerfview
        import viser

        self.run = run
        self.scene = run.scene
        self.classes = run.scene.classes
        self.module = run.module  # edited in place by the edit buttons
        self.original = copy.deepcopy(run.module.store.params.state_dict())
        self.original_groups = run.groups  # the evaluation's objects (psplat/predict/objects.py); edits subset it
        self.panoptic = has_labels(self.module)
        sem = self.module.heads["semantic"] if "semantic" in self.module.heads else None
        self.label_filter_px = getattr(sem, "filter_radius_px", None)  # the run's (None = off)
        self.edits: list[dict] = []
        self.hidden_objects: set[int] = set()
        self.hidden_classes: set[int] = set()
        self.selected: int | None = None
        self.mode = "rgb"
        self.opacity = 0.5
        self.last = None  # (maps, K, width, height) of the latest render, for picking and tests
        self.render_ms: list[float] = []
        self._syncing = False
        self._relabel()

        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction(self._up_direction())
        self.viewer = nerfview.Viewer(self.server, render_fn=self.render_fn, mode="rendering")
        self.lock = self.viewer.lock  # nerfview renders under it; edits and picks take it too
        self.viewer.render_tab_state.viewer_res = resolution
        self.viewer._rendering_tab_handles["viewer_res_slider"].value = resolution
        self._build_gui()
        try:  # nerfview's own "Rendering" folder (resolution slider, camera paths) after ours
            self.viewer._rendering_folder.order = 1000.0
        except (AttributeError, TypeError):
            pass
        self.server.on_client_connect(self._on_connect)
        self.server.scene.on_click()(self._on_click)

    # ------------------------------------------------------------------ state
    def _relabel(self) -> None:
        """Labels of the current (edited) module, and the module restricted to what is shown."""
        if self.panoptic:
            self.labels = gaussian_labels(self.module, self.classes.thing_ids, self.run.groups)
            self.objects = object_table(self.labels, self.classes.names)
        else:
            self.labels, self.objects = None, []
        self._apply_visibility()

    def _apply_visibility(self) -> None:
        if self.labels is None or not (self.hidden_objects or self.hidden_classes):
            self.shown, self.shown_labels, self.shown_groups = self.module, self.labels, self.run.groups
            return
        hide = torch.isin(self.labels.instance, torch.tensor(sorted(self.hidden_objects), dtype=torch.long,
                                                             device=self.labels.instance.device))
        hide |= torch.isin(self.labels.semantic, torch.tensor(sorted(self.hidden_classes), dtype=torch.long,
                                                              device=self.labels.semantic.device))
        shown = copy.deepcopy(self.module)
        keep_gaussians(shown, ~hide)
        self.shown, self.shown_labels = shown, subset_labels(self.labels, ~hide)
        self.shown_groups = None if self.run.groups is None else self.run.groups.subset(~hide)

    @property
    def num_queries(self) -> int:
        return int(self.labels.query_class.shape[0]) if self.labels is not None else 0

    def _up_direction(self) -> tuple[float, float, float]:
        """World up = minus the mean camera y axis (OpenCV cameras look along +z, y down)."""
        up = -self.scene.c2w[:, :3, 1].mean(0)
        return tuple(float(x) for x in up / up.norm().clamp_min(1e-9))

    # ------------------------------------------------------------------ rendering
    def render_fn(self, camera_state, render_tab_state) -> np.ndarray:
        width, height = render_tab_state.viewer_width, render_tab_state.viewer_height
        from nerfview._renderer import InterruptRenderException

        try:
            return self.render_image(camera_state.c2w, camera_state.get_K((width, height)), width, height)
        except InterruptRenderException:  # nerfview's way to drop a stale frame: let it through
            raise
        except Exception:  # nerfview exits the process on a render error; show it instead
            log.error("render failed:\n%s", traceback.format_exc())
            return np.full((height, width, 3), (90, 0, 0), np.uint8)

    @torch.no_grad()
    def render_image(self, c2w: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
        t0 = time.perf_counter()
        view = camera_view(torch.as_tensor(c2w, dtype=torch.float32), torch.as_tensor(K, dtype=torch.float32),
                           width, height)
        q_class = self.labels.query_class if self.labels is not None else None
        maps = render_labels(self.shown, view, self.mode, q_class, self.classes.thing_ids, self.shown_groups)
        img = colorize(maps, self.mode, self.classes.num_classes, self.num_queries, self.opacity,
                       self.selected)
        self.last = (maps, torch.as_tensor(K, dtype=torch.float32), width, height, c2w)
        self.render_ms.append(1000 * (time.perf_counter() - t0))
        return img

    def rerender(self) -> None:
        self.viewer.rerender(None)

    # ------------------------------------------------------------------ selection
    def select_at(self, x: float, y: float) -> int:
        """Select the object under the screen position (x, y) in [0, 1] of the latest render."""
        if self.last is None or self.labels is None:
            return 0

        _, K, width, height, c2w = self.last
        u, v = min(int(x * width), width - 1), min(int(y * height), height - 1)
        cam = Camera.from_c2w(torch.as_tensor(c2w, dtype=torch.float32), K, width, height)
        with self.lock:
            obj = pick_object(self.shown, self.shown_labels.instance, cam, u, v)
        self.set_selected(obj or None)
        return obj

    def set_selected(self, obj: int | None) -> None:
        self.selected = obj
        self.selection_md.content = self.describe(obj)
        self.rerender()

    def describe(self, obj: int | None) -> str:
        if not obj:
            return "**Selected:** nothing (click on an object)"
        o = next((o for o in self.objects if o.id == obj), None)
        if o is None:
            return f"**Selected:** object {obj} (no Gaussians left)"
        return f"**Selected:** object {o.id}: **{o.class_name}**, {o.count} Gaussians"

    def _on_click(self, event) -> None:
        self.select_at(*event.screen_pos)

    # ------------------------------------------------------------------ edits
    def edit(self, op: str) -> None:
        if not self.selected:
            self.status_md.content = "select an object first"
            return
        with self.lock:
            note = edit_run(self.run, **{op: str(self.selected)})  # self.module is run.module
            self.edits.append(note)
            self.hidden_objects.clear()
            self.hidden_classes.clear()
            self._relabel()
        self.status_md.content = f"{op} object {self.selected}: {note['gaussians_after']} Gaussians left"
        self._fill_object_panel()
        self.set_selected(None if op == "remove" else self.selected)

    def undo_all(self) -> None:
        with self.lock:
            params = self.module.store.params
            for k, v in self.original.items():
                params[k] = torch.nn.Parameter(v.clone())
            self.run.groups = self.original_groups
            self.edits.clear()
            self._relabel()
        self.status_md.content = "edits undone"
        self._fill_object_panel()
        self.set_selected(None)

    def save_as(self, out: str) -> Path:
        with self.lock:
            path = write_edited_run(self.run, out, list(self.edits))
        self.status_md.content = f"saved to {path}"
        return path

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.set_panel_label("psplat")
        with gui.add_folder("View"):
            modes = MODES if self.panoptic else ("rgb", "depth")
            self.mode_buttons = gui.add_button_group("Mode", modes)
            self.mode_buttons.on_click(lambda e: self._set_mode(e.target.value))
            self.mode_md = gui.add_markdown(f"mode: **{self.mode}**")
            op = gui.add_slider("Overlay opacity", 0.0, 1.0, 0.05, self.opacity)
            op.on_update(lambda _: self._set_opacity(op.value))
            if self.panoptic:  # head.label_filter_px: on as the run was scored; off renders faster
                snap = gui.add_checkbox("Snap labels to image edges", self.label_filter_px is not None,
                                        hint="labels guided-filtered by the RGB render (head.label_filter_px)")
                snap.on_update(lambda _: self._set_label_filter(snap.value))
        self.selection_md = gui.add_markdown(self.describe(None))
        self.status_md = gui.add_markdown(" ")
        if self.panoptic:
            with gui.add_folder("Edit"):
                gui.add_button("Remove selected").on_click(lambda _: self.edit("remove"))
                gui.add_button("Keep only selected").on_click(lambda _: self.edit("keep"))
                gui.add_button("Undo all edits").on_click(lambda _: self.undo_all())
                out = gui.add_text("Save as", str(self.run.run_dir) + "_edited")
                gui.add_button("Save").on_click(lambda _: self.save_as(out.value))
            self.objects_folder = gui.add_folder("Objects")
            self._fill_object_panel()
            self._class_boxes = {}
            with gui.add_folder("Classes (legend)"):
                colors = label_colors(self.classes.num_classes)
                for c in range(1, self.classes.num_classes):
                    name = self.classes.names[c]
                    box = gui.add_checkbox(f"{name}", True, hint="show / hide this class")
                    box.on_update(lambda e, c=c: self._toggle_class(c, e.target.value))
                    gui.add_rgb(f"{name} colour", tuple(int(x) for x in colors[c]), disabled=True)
                    gui.add_button(f"Isolate {name}").on_click(lambda _, c=c: self._isolate_class(c))
                    self._class_boxes[c] = box
        with gui.add_folder("Training views"):
            n = len(self.scene.train_ids)
            self.view_index = gui.add_slider("View", 0, max(n - 1, 1), 1, 0)
            gui.add_button("Go to view").on_click(lambda e: self.go_to_view(e.client, int(self.view_index.value)))
            show = gui.add_checkbox("Show frustums", True)
            show.on_update(lambda _: self._show_frustums(show.value))
        self._add_frustums()

    def _fill_object_panel(self) -> None:
        if not self.panoptic:
            return
        gui = self.server.gui
        for h in getattr(self, "_object_handles", []):
            h.remove()
        self._object_handles = []
        colors = label_colors(self.num_queries + 1)
        with self.objects_folder:
            show_all = gui.add_button("Show all")
            show_all.on_click(lambda _: self._show_all())
            self._object_handles.append(show_all)
            for o in self.objects:
                label = f"#{o.id} {o.class_name} ({o.count})"
                box = gui.add_checkbox(label, o.id not in self.hidden_objects, hint="show / hide")
                box.on_update(lambda e, i=o.id: self._toggle_object(i, e.target.value))
                sw = gui.add_rgb(f"#{o.id} colour", tuple(int(x) for x in colors[o.id]), disabled=True)
                iso = gui.add_button(f"Isolate #{o.id}")
                iso.on_click(lambda _, i=o.id: self._isolate(i))
                sel = gui.add_button(f"Select #{o.id}")
                sel.on_click(lambda _, i=o.id: self.set_selected(i))
                self._object_handles += [box, sw, iso, sel]
        self._object_boxes = {o.id: b for o, b in zip(self.objects, self._object_handles[1::4])}

    def _set_mode(self, mode: str) -> None:
        self.mode = mode
        self.mode_md.content = f"mode: **{mode}**"
        self.rerender()

    def _set_label_filter(self, on: bool) -> None:
        """Labels snapped to the render's edges (the run's head.label_filter_px) or not (faster)."""
        radius = (self.label_filter_px or DEFAULT_RADIUS_PX) if on else None
        with self.lock:
            for module in {id(self.module): self.module, id(self.shown): self.shown}.values():
                for head in module.heads.values():
                    if hasattr(head, "filter_radius_px"):
                        head.filter_radius_px = radius
        self.rerender()

    def _set_opacity(self, value: float) -> None:
        self.opacity = float(value)
        self.rerender()

    def _visibility_changed(self) -> None:
        with self.lock:
            self._apply_visibility()
        self.rerender()

    def _toggle_object(self, obj: int, show: bool) -> None:
        if self._syncing:
            return
        (self.hidden_objects.discard if show else self.hidden_objects.add)(obj)
        self._visibility_changed()

    def _toggle_class(self, c: int, show: bool) -> None:
        if self._syncing:
            return
        (self.hidden_classes.discard if show else self.hidden_classes.add)(c)
        self._visibility_changed()

    def _isolate(self, obj: int) -> None:
        """Show only this object (stuff classes and every other object hidden)."""
        self.hidden_objects = {o.id for o in self.objects if o.id != obj}
        self.hidden_classes = set(self.classes.stuff_ids)
        self._sync_boxes()
        self._visibility_changed()

    def _isolate_class(self, c: int) -> None:
        """Show only class c (its Gaussians and the objects voted to it)."""
        self.hidden_classes = {k for k in range(1, self.classes.num_classes) if k != c}
        self.hidden_objects = {o.id for o in self.objects if o.class_id != c}
        self._sync_boxes()
        self._visibility_changed()

    def _show_all(self) -> None:
        self.hidden_objects.clear()
        self.hidden_classes.clear()
        self._sync_boxes()
        self._visibility_changed()

    def _sync_boxes(self) -> None:
        """Checkboxes follow the hidden sets (their callbacks, which viser may fire, are muted)."""
        self._syncing = True
        try:
            for i, box in self._object_boxes.items():
                box.value = i not in self.hidden_objects
            for c, box in self._class_boxes.items():
                box.value = c not in self.hidden_classes
        finally:
            self._syncing = False

    # ------------------------------------------------------------------ cameras
    def _train_camera(self, k: int) -> tuple[np.ndarray, float]:
        """Training view k -> (c2w [4, 4], vertical fov in radians)."""
        i = self.scene.train_ids[k]
        fy = float(self.scene.K[i][1, 1])
        return self.scene.c2w[i].numpy(), 2 * float(np.arctan(self.scene.height / 2 / fy))

    def _show_frustums(self, visible: bool) -> None:
        for f in self._frustums:
            f.visible = visible

    def _add_frustums(self) -> None:
        aspect = self.scene.width / self.scene.height
        self._frustums = []
        for k in range(len(self.scene.train_ids)):
            c2w, fov = self._train_camera(k)
            wxyz, pos = c2w_to_viser(c2w)
            frustum = self.server.scene.add_camera_frustum(
                f"/train_views/{k}", fov=fov, aspect=aspect, scale=0.05, thickness=0.003,
                wxyz=wxyz, position=pos, color=(120, 180, 255))
            frustum.on_click(lambda e, k=k: self.go_to_view(e.client, k))
            self._frustums.append(frustum)

    def go_to_view(self, client, k: int) -> None:
        c2w, fov = self._train_camera(k)
        wxyz, pos = c2w_to_viser(c2w)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            with c.atomic():
                c.camera.fov = fov
                c.camera.wxyz = wxyz
                c.camera.position = pos
        self.view_index.value = k

    def _on_connect(self, client) -> None:
        self.go_to_view(client, 0)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m psplat.tools.view", description=__doc__.split("\n\n")[1])
    ap.add_argument("run", help="run folder (with .hydra/config.yaml and checkpoints/) or a .ckpt file")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--host", default="0.0.0.0")
    ap.add_argument("--res", type=int, default=DEFAULT_RES, help="initial Viewer Res (max side, px)")
    args = ap.parse_args(argv)
    require_viewer_extra()

    logging.basicConfig(level=logging.INFO)
    viewer = PanopticViewer(load_run(args.run), port=args.port, host=args.host, resolution=args.res)
    print(f"psplat viewer on http://localhost:{args.port} (Ctrl+C to stop)")
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        viewer.server.stop()
