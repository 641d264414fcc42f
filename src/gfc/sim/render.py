"""Rendering: a fixed 640x480 view of both arms, the table and every object (TinyRenderer)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet as pb

if TYPE_CHECKING:
    from gfc.sim.world import World

#: camera in front of the table, looking back at the arms from above
CAMERA_TARGET = (0.35, 0.0, 0.05)
CAMERA_DISTANCE = 1.9
CAMERA_YAW = 90.0  # looking along -x
CAMERA_PITCH = -42.0


def render_rgb(world: World, width: int = 640, height: int = 480) -> np.ndarray:
    """An (H, W, 3) uint8 image of the world."""
    view = pb.computeViewMatrixFromYawPitchRoll(CAMERA_TARGET, CAMERA_DISTANCE, CAMERA_YAW,
                                                CAMERA_PITCH, 0.0, 2,
                                                physicsClientId=world.client)
    proj = pb.computeProjectionMatrixFOV(50.0, width / height, 0.05, 5.0,
                                         physicsClientId=world.client)
    img = pb.getCameraImage(width, height, view, proj, shadow=0,
                            lightDirection=[0.4, -0.3, 1.0], renderer=pb.ER_TINY_RENDERER,
                            physicsClientId=world.client)
    rgba = np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)
    return rgba[:, :, :3].copy()


def save_png(image: np.ndarray, path: str | Path) -> Path:
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, image)
    return path


def save_animation(frames: list[np.ndarray], path: str | Path, fps: int = 15) -> Path:
    """Frames of an executed skill sequence as a GIF (or MP4 if the suffix says so)."""
    import imageio.v2 as imageio

    if not frames:
        raise ValueError("no frames to save")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return path
