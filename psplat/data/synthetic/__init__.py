"""Procedural indoor RGB-D scene with panoptic ground truth and segmenter-like pseudo masks.

The default scene for training, tests and benchmarks, written in the ScanNet export layout
(`scene_writer`) so the one reader serves it and real ScanNet scans alike.

The scene
---------
A closed 6 x 5 x 2.8 m room (world frame: z up, floor at z = 0, room spans x in [0, 6],
y in [0, 5]).  Stuff: wall (four walls, per-wall tint, one striped accent wall, white skirting),
floor (0.6 m tiles with grout), ceiling, rug (a thin slab under the coffee table).  Things, 14
instances of 6 classes, each built from analytic primitives (yaw-rotated boxes, vertical
cylinders, spheres):
    table x2    dining table (top + 4 legs) and a round coffee table (cylinders)
    chair x4    around the dining table, partly tucked under it (table/chair occlusions;
                chairs of one side overlap each other from most viewpoints)
    sofa x1     against the back wall (base, back, arms, two cushions)
    cabinet x2  side by side against the left wall, touching (with metal handles)
    box x3      cardboard boxes on the right: one stacked on another, a third touching them
    lamp x2     floor lamps in the back corners (drum shade / globe shade)
Three picture frames hang on the walls and are *unlabelled* (class 0 = void, instance 0),
mimicking the unannotated clutter of real scans; they are the only void pixels (~2%).
Default 80 frames, GT pixel shares: wall 49%, table 17%, floor 11%, chair 10%, sofa 4%,
cabinet 3%, ceiling 2%, void 2%, rug/box 1%, lamp 0.5%.  Generating it takes ~10 s on 2 cores
(vectorised numpy ray casting, culled per primitive by its projected bounding box).

Appearance is view-independent: albedo from procedural textures evaluated on 3D (object-local)
surface coordinates, hence multi-view consistent -- smooth value noise (walls, fabric,
cardboard), wood rings (tables, cabinets), tiles (floor), stripes (accent wall, rug), a
per-instance base colour -- times Lambertian shading by two fixed directional lights plus
ambient; lamp shades add a constant glow.  Textures are kept low-frequency (features of
several pixels at 160x120) and colour is rendered with supersample x supersample samples per
pixel (box filter), so edges are anti-aliased like a real camera's.

Options off the tuned case (all off by default; see SyntheticSceneConfig): `noise_scale` /
`noise_kind` scale the pseudo-mask and depth noise, all together or one kind at a time (the
robustness ladder); `specular` adds a view-dependent Blinn-Phong highlight on glossy materials;
`exposure_std` changes exposure and white balance per training frame; `depth_hole_rate`,
`depth_max_m` and a small `loops` (a short camera path, hence a small scene scale) reproduce a
real RGB-D capture (conf/experiment/robustness_real.yaml).

The house (`layout="house"`, the scale benchmark's scene; `psplat.data.synthetic.house`)
------------------------------------------------------------------------------------------
`rooms` (6) copies of that room side by side on a grid of rows of three, each jittered by its
own seed stream and given its own instance ids (6 rooms: 84 thing instances), the camera
walking through them in turn (an equal share of the frames in each, on that room's own loop
path).  Rooms are closed boxes, so a frame sees one room.  At 640x480 with supersample=1 a
frame costs ~0.3 s on one core; `ensure_synthetic_scene` renders large scenes in one forked
worker per available CPU and writes frame by frame (memory: one frame per worker), with a tqdm
progress bar.

The camera (60 deg horizontal FoV, square pixels, principal point at the image centre) follows
a smooth path of `loops` (1.3) loops on an ellipse around the room centre at 1.2-1.7 m height,
looking across the room at the opposite side with smoothly varying yaw and pitch (some frames
see the ceiling), plus small per-frame handheld jitter; the last 0.3 loop revisits the start.
Depth is the camera-space z in uint16 millimetres with Kinect-like noise (std depth_noise *
z^2) and holes at a share of depth-discontinuity pixels; labels and depth are sampled at pixel
centres.  Every 5th frame (index % 5 == 2) is held out for test in splits.json.

Pseudo masks come from `pseudo_masks.make_pseudo_masks` (per-frame permuted ids, boundary
jitter, class flips, misses, merges of touching same-class instances).

    python -m psplat.data.synthetic --out DIR [--width 160 --height 120 --frames 80 --seed 0]

writes one (plus DIR/preview.png: RGB | depth | GT panoptic | pseudo panoptic) and prints a
summary; `ensure_synthetic_scene(cache_dir, **overrides)` is the cached entry point.

Modules (one job each): `config` (SyntheticSceneConfig, classes, room size), `layout` (objects
and their primitives), `raycast` (numpy ray casting), `materials` (textures and lighting),
`camera` (intrinsics, camera path), `house` (rooms, their offsets, the walk), `generate`
(frames, streamed writing, the cached entry point),
`preview` (colour maps, montage, summary), `cli` (the command line).
"""

from psplat.data.synthetic.camera import camera_path, intrinsics, look_at
from psplat.data.synthetic.cli import main
from psplat.data.synthetic.config import CLASSES, GENERATOR_VERSION, ROOM, SyntheticSceneConfig
from psplat.data.synthetic.generate import (
                                            FrameData,
                                            SyntheticScene,
                                            ensure_synthetic_scene,
                                            generate_scene,
                                            make_frame,
                                            render_frame,
                                            stream_synthetic_scene,
                                            write_synthetic_scene,
)
from psplat.data.synthetic.house import FramePlan, frame_plan
from psplat.data.synthetic.layout import Layout, build_layout
from psplat.data.synthetic.preview import colorize_depth, colorize_panoptic, summarize, write_preview
from psplat.data.synthetic.raycast import cast_rays

__all__ = [
    "CLASSES", "GENERATOR_VERSION", "ROOM", "SyntheticSceneConfig", "SyntheticScene", "Layout",
    "build_layout", "cast_rays", "camera_path", "intrinsics", "look_at", "render_frame",
    "FramePlan", "frame_plan", "FrameData", "make_frame",
    "generate_scene", "write_synthetic_scene", "stream_synthetic_scene", "ensure_synthetic_scene",
    "colorize_panoptic", "colorize_depth", "write_preview", "summarize", "main",
]
