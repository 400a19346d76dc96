"""Intrinsics and the camera path (loops on an ellipse around the room, handheld jitter)."""

from __future__ import annotations

import numpy as np

from psplat.data.synthetic.config import ROOM, SyntheticSceneConfig


def intrinsics(config: SyntheticSceneConfig) -> np.ndarray:
    """-> [3, 3] pinhole K, square pixels, principal point at the image centre."""
    fx = config.width / (2 * np.tan(np.radians(config.hfov_deg) / 2))
    return np.array([[fx, 0, config.width / 2], [0, fx, config.height / 2], [0, 0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """-> [4, 4] camera-to-world, OpenCV axes (x right, y down, z forward), world z up."""
    fwd = target - eye
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    c2w = np.eye(4)
    c2w[:3, :3] = np.stack([right, down, fwd], axis=1)
    c2w[:3, 3] = eye
    return c2w


def _small_rotation(rng: np.random.Generator, std_deg: float) -> np.ndarray:
    """Random rotation with angle ~ N(0, std) about a random axis (Rodrigues)."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(std_deg) * rng.standard_normal()
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def camera_path(config: SyntheticSceneConfig, num_frames: int | None = None, stream: tuple[int, ...] = ()
                ) -> np.ndarray:
    """-> [F, 4, 4] camera-to-world poses in room coordinates: `loops` loops on an ellipse,
    looking across the room.  F = num_frames (default config.num_frames); stream: extra seed
    words, so each room of a house gets its own path (empty: the default room's path)."""
    rng = np.random.default_rng([int(config.seed), 11, *stream])
    num_frames = config.num_frames if num_frames is None else int(num_frames)
    W, D, _ = ROOM
    cx, cy = W / 2, D / 2
    phase = rng.uniform(0, 2 * np.pi, 6)
    theta0 = rng.uniform(0, 2 * np.pi)
    poses = []
    for i in range(num_frames):
        s = i / max(num_frames - 1, 1)
        theta = theta0 + 2 * np.pi * config.loops * s
        rho = 1 + 0.1 * np.sin(3 * theta + phase[0])
        eye = np.array([cx + 1.65 * rho * np.cos(theta), cy + 1.2 * rho * np.sin(theta),
                        1.45 + 0.22 * np.sin(2 * np.pi * 2.3 * s + phase[1])])
        psi = theta + np.pi + 0.65 * np.sin(2 * np.pi * 3.1 * s + phase[2])  # look across the room
        target = np.array([cx + 1.6 * np.cos(psi), cy + 1.3 * np.sin(psi),
                           0.8 + 0.55 * np.sin(2 * np.pi * 1.7 * s + phase[3])])
        c2w = look_at(eye, target)
        c2w[:3, :3] = _small_rotation(rng, config.pose_jitter_deg) @ c2w[:3, :3]
        c2w[:3, 3] += config.pose_jitter_m * rng.standard_normal(3)
        poses.append(c2w)
    return np.stack(poses)
