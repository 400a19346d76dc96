"""Checks a scene must pass before training starts, shared by every reader.

Each function raises `SceneFormatError` (a `ValueError`) or `FileNotFoundError` with a message
that names the file (and the frame where there is one) and says what was expected, so that a bad
scene fails at load, never after a long run.  Readers call them on what they read:

    check_scene_root(root)                          the folder exists, is a folder, is not empty
    decode_image_strict(path, flags, what, frame)   cv2 decode that fails on a corrupt JPEG/PNG
    find_color_file(root, frame)                    colour path; error if both .png and .jpg exist
    check_pose(c2w, path, frame)                    rigid 4x4: orthonormal rotation, det +1, 0 0 0 1
    check_intrinsics(K, path, (W, H))               fx, fy > 0, finite, principal point inside
    check_map_size(map, colour_wh, path, frame)     depth/label map the colour frame's size
    check_class_ids(labels, classes, path, frame)   every id a mask uses is in the class table
    check_frame_sets(root, folders, frames)         (no splits.json) every folder has every frame
    check_split_lists(train, test, path)            no duplicates, both splits non-empty
    check_classes_for_instances(classes, path)      at least one thing class for the instance head

The checks are written by hand: no library validates the ScanNet export layout.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterable, Sequence

import cv2
import numpy as np

COLOR_EXTS = (".jpg", ".jpeg", ".png")
POSE_TOL = 1e-3  # |R^T R - I| and |det R - 1|: ScanNet's 6-decimal text poses are ~1e-6 off
ASPECT_TOL = 0.01  # relative aspect-ratio difference allowed for lower-resolution maps


class SceneFormatError(ValueError):
    """A scene file exists but its content breaks the layout (size, dtype, ids, splits)."""


# ----------------------------------------------------------------------------- the scene folder

def check_scene_root(root: str | Path) -> Path:
    """root must be an existing, non-empty folder (data.root); returns it as a Path."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"data.root={root}: the scene folder does not exist")
    if not root.is_dir():
        raise SceneFormatError(f"data.root={root}: is a file, expected the scene folder "
                               "(holding color/, depth/, pose/, intrinsic/, classes.json)")
    if not any(root.iterdir()):
        raise SceneFormatError(f"data.root={root}: the scene folder is empty (expected color/, depth/, "
                               "pose/, intrinsic/, pseudo_semantic/, pseudo_instance/, classes.json)")
    return root


def find_color_file(root: str | Path, frame: str) -> Path:
    """The one colour file of a frame; two (e.g. 5.png and 5.jpg) are ambiguous and an error."""
    folder = Path(root) / "color"
    found = [folder / f"{frame}{ext}" for ext in COLOR_EXTS if (folder / f"{frame}{ext}").is_file()]
    if len(found) > 1:
        raise SceneFormatError(f"{found[0]}: frame {frame} has several colour files "
                               f"({', '.join(p.name for p in found)}); keep exactly one")
    if not found:
        raise FileNotFoundError(f"{folder / frame}.jpg|.png: colour image of frame {frame} not found")
    return found[0]


def check_frame_sets(root: str | Path, folders: Iterable[tuple[str, str]], frames: Sequence[str]) -> None:
    """Without splits.json every frame must exist in every folder: a frame missing from one
    folder would silently shift the default split.

    folders: (folder name, file suffix) pairs, e.g. ("depth", ".png"); frames: the colour frames.
    A file in a folder whose frame has no colour image is an error too.
    """
    root = Path(root)
    expected = set(frames)
    for folder, suffix in folders:
        d = root / folder
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: folder not found (expected {folder}/<frame>{suffix})")
        have = {p.stem for p in d.iterdir() if p.suffix.lower() == suffix and p.stem.isdigit()}
        missing, extra = sorted(expected - have, key=int), sorted(have - expected, key=int)
        if missing:
            more = f" (also frames {missing[1:6]})" if len(missing) > 1 else ""
            raise FileNotFoundError(f"{d / missing[0]}{suffix}: frame {missing[0]} has a colour image but no "
                                    f"{folder} file{more}, and there is no splits.json to say which frames "
                                    "to use")
        if extra:
            more = f" (also frames {extra[1:6]})" if len(extra) > 1 else ""
            raise SceneFormatError(f"{d / extra[0]}{suffix}: frame {extra[0]} has a {folder} file but no colour "
                                   f"image in {root / 'color'}{more}, and there is no splits.json")


# ----------------------------------------------------------------------------- images

_STDERR_LOCK = threading.Lock()
# libjpeg / libpng report damaged data as *warnings* on the C stderr and still return pixels
# (grey rows for a truncated JPEG); these are the lines that mean the pixels are wrong.  Benign
# warnings (e.g. libpng's "iCCP: known incorrect sRGB profile") are passed on, not raised.
_DECODER_COMPLAINTS = ("corrupt jpeg data", "premature end", "bad huffman", "invalid jpeg", "libpng error",
                       "crc error", "incorrect data check", "extra compressed data", "not enough image data",
                       "too much image data", "truncated")


def _read_capturing_stderr(path: Path, flags: int) -> tuple[np.ndarray | None, str]:
    """cv2.imread with the process's C-level stderr (fd 2) captured: OpenCV has no strict mode,
    so the decoder's own warning line is the only signal of a damaged stream."""
    with _STDERR_LOCK, tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            image = cv2.imread(str(path), flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", "replace")
    return image, text


def _head_and_tail(path: Path, n: int = 16) -> tuple[bytes, bytes]:
    with open(path, "rb") as f:
        head = f.read(n)
        f.seek(max(path.stat().st_size - n, 0))
        return head, f.read(n)


def _jpeg_complete(tail: bytes) -> bool:
    """A JPEG stream ends with the EOI marker FF D9 (a truncated file does not)."""
    return tail.rstrip(b"\x00")[-2:] == b"\xff\xd9"


def decode_image_strict(path: str | Path, flags: int, what: str, frame: str | None = None) -> np.ndarray:
    """Read an image with cv2 `flags`; a missing, undecodable, truncated or damaged file raises.

    Damage is what the decoder itself reports (libjpeg's "Corrupt JPEG data", libpng's CRC and
    stream warnings) plus a missing JPEG end marker.  Other text the decoder prints is passed on.
    """
    path = Path(path)
    of = f" of frame {frame}" if frame is not None else ""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what}{of} not found")
    if path.stat().st_size == 0:
        raise SceneFormatError(f"{path}: {what}{of} is an empty file")
    image, text = _read_capturing_stderr(path, flags)
    if image is None:
        raise SceneFormatError(f"{path}: unreadable {what}{of} (expected an image file)"
                               + (f"; decoder said: {text.strip()}" if text.strip() else ""))
    damaged = [line for line in text.splitlines() if any(k in line.lower() for k in _DECODER_COMPLAINTS)]
    head, tail = _head_and_tail(path)
    if head[:2] == b"\xff\xd8" and not _jpeg_complete(tail):
        damaged.append("the JPEG stream has no end marker (truncated file)")
    if damaged:
        raise SceneFormatError(f"{path}: corrupt {what}{of} ({'; '.join(damaged)}); re-export this file")
    if text.strip():
        sys.stderr.write(text)
    return image


def check_map_size(array: np.ndarray, color_wh: tuple[int, int], path: str | Path, frame: str,
                   what: str, allow_lower: bool = False) -> None:
    """array [H, W, ...] must be the colour frame's size color_wh = (W, H).

    With allow_lower (an explicit option, e.g. ScanNet++ iPhone depth), a smaller map of the
    same aspect ratio (within 1%) is accepted; a transposed or stretched map never is.
    """
    w, h = int(array.shape[1]), int(array.shape[0])
    cw, ch = int(color_wh[0]), int(color_wh[1])
    if (w, h) == (cw, ch):
        return
    if allow_lower and w <= cw and h <= ch and abs((w / h) / (cw / ch) - 1) <= ASPECT_TOL:
        return
    hint = " (transposed?)" if (w, h) == (ch, cw) else ""
    rule = ("a smaller map must keep the colour aspect ratio" if allow_lower else
            "set data.lower_res_maps=true only if your depth/labels are lower-resolution on purpose")
    raise SceneFormatError(f"{path}: {what} of frame {frame} is {w}x{h} (WxH) but its colour frame is "
                           f"{cw}x{ch}{hint}; {rule}")


# ----------------------------------------------------------------------------- geometry

def check_pose(c2w: np.ndarray, path: str | Path, frame: str, tol: float = POSE_TOL) -> None:
    """c2w [4, 4], finite: a rigid camera-to-world matrix (rotation orthonormal with det +1 to
    `tol`, bottom row 0 0 0 1).  Scaled, sheared, mirrored or singular matrices raise."""
    c2w = np.asarray(c2w, dtype=np.float64)
    if not np.allclose(c2w[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        raise SceneFormatError(f"{path}: pose of frame {frame} must have bottom row 0 0 0 1, got "
                               f"{np.array2string(c2w[3], precision=4)}")
    R = c2w[:3, :3]
    det = float(np.linalg.det(R))
    if abs(det) < 1e-9:
        raise SceneFormatError(f"{path}: pose of frame {frame} is singular (det of its rotation is {det:.3g})")
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > tol or abs(det - 1.0) > tol:
        raise SceneFormatError(f"{path}: pose of frame {frame} is not rigid: its rotation must be orthonormal "
                               f"with det +1 (|R^T R - I| = {err:.3g}, det = {det:.4g}, tolerance {tol:g})")


def check_intrinsics(K: np.ndarray, path: str | Path, size: tuple[int, int]) -> None:
    """K [3, 3] pixel intrinsics of an image of size (W, H): fx, fy > 0 and finite, principal
    point inside the image, last row 0 0 1."""
    K = np.asarray(K, dtype=np.float64)
    w, h = size
    if not np.isfinite(K).all():
        raise SceneFormatError(f"{path}: intrinsics must be finite, got\n{K}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0 or fy <= 0:
        raise SceneFormatError(f"{path}: focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
    if not (0 < cx < w and 0 < cy < h):
        raise SceneFormatError(f"{path}: principal point ({cx:g}, {cy:g}) lies outside the {w}x{h} colour "
                               "image (expected pixel units at the colour resolution)")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise SceneFormatError(f"{path}: intrinsics' last row must be 0 0 1, got {K[2]}")


# ----------------------------------------------------------------------------- labels and splits

def check_class_ids(labels: np.ndarray, classes, path: str | Path, frame: str) -> None:
    """Every id in labels [H, W] must be a class of `classes` (a ClassTable)."""
    top = int(labels.max()) if labels.size else 0
    if top >= classes.num_classes:
        raise SceneFormatError(f"{path}: frame {frame} holds class id {top} but the class table has "
                               f"{classes.num_classes} classes (ids 0..{classes.num_classes - 1})")


def check_split_lists(train: Sequence[str], test: Sequence[str], path: str | Path) -> None:
    """No frame twice within a split, and both splits non-empty (path: the splits' source)."""
    for part, names in (("train", train), ("test", test)):
        seen, dup = set(), []
        for f in names:
            if f in seen and f not in dup:
                dup.append(f)
            seen.add(f)
        if dup:
            raise SceneFormatError(f"{path}: frame(s) {dup[:5]} appear more than once in the {part} split")
        if not names:
            raise SceneFormatError(f"{path}: the {part} split is empty")


def check_classes_for_instances(classes, path: str | Path) -> None:
    """The instance head needs at least one thing class (else: head=none, or mark one thing)."""
    if not classes.thing_ids:
        raise SceneFormatError(f"{path}: no class has \"thing\": true, but the instance head needs at least "
                               "one thing class; mark the object classes as things, or train without "
                               "the panoptic heads (head=none)")
