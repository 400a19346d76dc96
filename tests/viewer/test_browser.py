"""The viewer in a real browser: Debian's chromium, headless, driven by Playwright.

Playwright's own browser download cannot work offline, so it is pointed at /usr/bin/chromium
(CI installs it: .ci/run).  The viewer runs in this process on a free localhost port.
PSPLAT_VIEWER_SCREENSHOT=<png> also saves the screenshot there (docs/viewer.png is made so);
PSPLAT_VIEWER_RUN=<run folder> shows that run instead of the shared short one.
"""

import copy
import dataclasses
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         # WebGL (viser draws with three.js) on the software rasteriser, as --disable-gpu needs
         "--enable-unsafe-swiftshader"]

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).is_file(),
                                reason=f"{CHROMIUM} is absent (Debian: apt-get install chromium)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout: float, what: str):
    end = time.time() + timeout
    while time.time() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _canvas_shot(page, box) -> np.ndarray:
    import cv2

    png = page.screenshot(clip=box)
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]


def _dismiss_notifications(page) -> None:
    """Close viser's toasts (e.g. "software WebGL detected") so the screenshot shows the scene."""
    for button in page.locator(".mantine-Notification-root button").all():
        try:
            button.click(timeout=1000)
        except Exception:  # a toast that closed itself meanwhile
            pass


def _deepest_pixel(mask: np.ndarray) -> tuple[int, int]:
    """(x, y) of the mask pixel farthest from its boundary: a click there is well inside."""
    import cv2

    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    y, x = np.unravel_index(int(dist.argmax()), dist.shape)
    return int(x), int(y)


@pytest.fixture()
def viewer(loaded_run):
    pytest.importorskip("viser", reason="the viewer extra is not installed (pip install 'psplat[viewer]')")
    pytest.importorskip("nerfview", reason="the viewer extra is not installed (pip install 'psplat[viewer]')")
    from psplat.tools.run_folder import load_run
    from psplat.tools.view.app import PanopticViewer

    other = os.environ.get("PSPLAT_VIEWER_RUN")
    run = load_run(other) if other else dataclasses.replace(loaded_run, module=copy.deepcopy(loaded_run.module))
    v = PanopticViewer(run, port=_free_port(), host="127.0.0.1", resolution=256)
    yield v
    v.server.stop()


def test_viewer_renders_switches_mode_and_selects_on_click(viewer, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (dev extra)")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, headless=True, args=FLAGS,
            viewport={"width": 1100, "height": 700})
        try:
            page = ctx.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{viewer.server.get_port()}", wait_until="load")
            canvas = page.locator("canvas").first
            canvas.wait_for(state="visible", timeout=30_000)
            _wait(lambda: len(viewer.render_ms) >= 2, 60, "the viewer's first renders")
            time.sleep(2.0)  # let nerfview reach its full-resolution ("high") render
            box = canvas.bounding_box()
            rgb = _canvas_shot(page, box)
            shot = tmp_path / "viewer.png"
            page.screenshot(path=str(shot))
            assert not errors, errors
            # not blank, not an error page: a varied picture over the canvas
            assert rgb.std() > 15 and len(np.unique(rgb.reshape(-1, 3) // 32, axis=0)) > 8

            page.get_by_role("button", name="semantic", exact=True).click()
            _wait(lambda: viewer.mode == "semantic" and viewer.last and "class" in viewer.last[0], 30,
                  "a semantic render")
            time.sleep(2.0)
            sem = _canvas_shot(page, box)
            assert np.abs(sem.astype(float) - rgb.astype(float)).mean() > 10

            maps = viewer.last[0]
            obj_map = maps["object"].cpu().numpy()
            ids, counts = np.unique(obj_map[obj_map > 0], return_counts=True)
            assert len(ids), "no object in view"
            target = int(ids[counts.argmax()])
            x, y = _deepest_pixel(obj_map == target)
            h, w = obj_map.shape
            page.mouse.click(box["x"] + (x + 0.5) / w * box["width"], box["y"] + (y + 0.5) / h * box["height"])
            name = next(o.class_name for o in viewer.objects if o.id == target)
            panel = page.get_by_text(f"object {target}:")
            panel.wait_for(timeout=30_000)
            assert name in panel.inner_text()
            assert viewer.selected == target
            time.sleep(1.5)
            _dismiss_notifications(page)
            page.screenshot(path=str(shot))
            if os.environ.get("PSPLAT_VIEWER_SCREENSHOT"):
                shutil.copy(shot, os.environ["PSPLAT_VIEWER_SCREENSHOT"])
        finally:
            ctx.close()
