"""What each frame shows: the room(s), their place in the world, and the camera's walk.

"room" (the default scene): one room at the origin, the camera on `camera_path`.
"house" (the scale benchmark's scene): `rooms` copies of the furnished room, each jittered by its
own seed stream (placement, colours, textures) and given its own instance ids (14 per room),
laid out on a grid of rows of three with 0.2 m between neighbouring rooms.  The camera walks
through them in turn (snake order over the grid, so consecutive rooms are neighbours), spending
an equal share of the frames in each on that room's own `camera_path`.  Rooms are closed boxes
(no doorways), so a frame sees exactly one room and is rendered with that room's layout alone,
in room coordinates; only the pose written to disk is moved into the world.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from psplat.data.synthetic.camera import camera_path
from psplat.data.synthetic.config import ROOM, SyntheticSceneConfig
from psplat.data.synthetic.layout import Layout, build_layout

#: rooms per row of the house grid, and the gap (wall thickness) between rooms (metres)
HOUSE_ROW = 3
HOUSE_GAP_M = 0.2


@dataclass(frozen=True, eq=False)
class FramePlan:
    """Rooms (R layouts, room coordinates), their world offsets and the F frames' walk."""

    layouts: list[Layout]
    offsets: np.ndarray  # [R, 3] world position of each room's origin corner
    room: np.ndarray  # [F] int: the room each frame is in
    c2w_room: np.ndarray  # [F, 4, 4] camera-to-room poses (what is rendered)

    @property
    def c2w(self) -> np.ndarray:
        """[F, 4, 4] camera-to-world poses (what is written)."""
        out = self.c2w_room.copy()
        if self.offsets.any():  # (the default room's poses are left exactly as computed)
            out[:, :3, 3] += self.offsets[self.room]
        return out


def _renumbered(layout: Layout, first_id: int) -> Layout:
    """The layout with thing instance ids shifted by first_id - 1 (stuff/void keep 0)."""
    shift = first_id - 1
    objects = [dataclasses.replace(o, instance_id=o.instance_id + shift) if o.instance_id > 0 else o
               for o in layout.objects]
    ids = np.where(layout.instance_id > 0, layout.instance_id + shift, 0)
    return dataclasses.replace(layout, objects=objects, instance_id=ids)


def room_offsets(rooms: int) -> np.ndarray:
    """-> [R, 3] room origins in walking order (snake over rows of HOUSE_ROW)."""
    W, D, _ = ROOM
    out = []
    for k in range(rooms):
        row, col = divmod(k, HOUSE_ROW)
        if row % 2:
            col = HOUSE_ROW - 1 - col
        out.append((col * (W + HOUSE_GAP_M), row * (D + HOUSE_GAP_M), 0.0))
    return np.asarray(out, dtype=np.float64)


def frame_plan(config: SyntheticSceneConfig) -> FramePlan:
    """The scene's rooms and camera walk for a config."""
    if config.layout == "room":
        return FramePlan([build_layout(config.seed)], np.zeros((1, 3)),
                         np.zeros(config.num_frames, np.int64), camera_path(config))
    rooms, frames = int(config.rooms), int(config.num_frames)
    room = (np.arange(frames) * rooms) // frames  # contiguous, equal shares (+-1 frame)
    layouts, poses, first = [], [], 1
    for k in range(rooms):
        layout = _renumbered(build_layout(config.seed, stream=(k,)), first)
        first += sum(o.instance_id > 0 for o in layout.objects)
        layouts.append(layout)
        poses.append(camera_path(config, num_frames=int((room == k).sum()), stream=(k,)))
    return FramePlan(layouts, room_offsets(rooms), room, np.concatenate(poses))
