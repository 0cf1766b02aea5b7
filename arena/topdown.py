"""Top-down frames of a world and videos of episodes (for people, not for robots).

:func:`top_down` draws every room side by side in its own frame (so it works for any
room layout): floor, walls, obstacles, chargers with their plates, and each robot as
its footprint with a line along its heading in its screen's colour. :func:`write_gif`
writes frames as an animated GIF with Pillow (a matplotlib dependency).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from agents.perception import COLOURS
from arena.sensors.scene import FLOOR_RGB, OBSTACLE_RGB, PLATE_RGB, WALL_RGB

__all__ = ["top_down", "with_inset", "write_gif"]

_SCREEN_RGB = {0: (20, 20, 20), 1: COLOURS["red"].rgb, 2: COLOURS["blue"].rgb, 3: (250, 250, 250)}


def top_down(world, scale_px_per_m: float = 150.0, rooms=None) -> np.ndarray:
    """An RGB image of the given rooms (default all), side by side."""
    cfg = world.config
    W, H = cfg.size_m
    rooms = list(range(cfg.n_rooms)) if rooms is None else list(rooms)
    gap = cfg.room_gap_m if len(rooms) > 1 else 0.0
    s = scale_px_per_m
    img = np.empty((int(round(H * s)), int(round((len(rooms) * W + (len(rooms) - 1) * gap) * s)), 3), dtype=np.uint8)
    img[:] = (30, 30, 30)
    line = max(1, int(s * 0.02))
    for slot, k in enumerate(rooms):
        ox = slot * (W + gap)
        origin = world.room_origin[k]

        def px(p, ox=ox, origin=origin):
            q = np.asarray(p, dtype=float) - origin
            return (int(round((ox + q[0]) * s)), int(round((H - q[1]) * s)))

        cv2.rectangle(img, px(origin + (0, H)), px(origin + (W, 0)), FLOOR_RGB, -1)
        cv2.rectangle(img, px(origin + (0, H)), px(origin + (W, 0)), WALL_RGB, line)
        for x0, y0, x1, y1 in cfg.obstacles:
            cv2.rectangle(img, px(origin + (x0, y1)), px(origin + (x1, y0)), OBSTACLE_RGB, -1)
        for c in world.chargers[world.charger_room == k]:
            cv2.circle(img, px(c), int(round(cfg.charger_radius_m * s)), COLOURS["green"].rgb, -1, cv2.LINE_AA)
            cv2.circle(img, px(c), max(1, int(round(cfg.plate_radius_m * s))), PLATE_RGB, -1, cv2.LINE_AA)
        r = cfg.footprint_radius_m
        for i in np.flatnonzero(world.room == k):
            p = world.x[i, 6:8]
            body = (70, 70, 70) if world.alive[i] else (40, 40, 40)
            cv2.circle(img, px(p), max(2, int(round(r * s))), body, -1, cv2.LINE_AA)
            head = p + r * np.array([math.cos(world.x[i, 4]), math.sin(world.x[i, 4])])
            colour = _SCREEN_RGB[int(world.screens[i])] if world.alive[i] else body
            cv2.line(img, px(p), px(head), colour, line, cv2.LINE_AA)
    return img


def with_inset(frame: np.ndarray, inset: np.ndarray, scale: int = 2) -> np.ndarray:
    """``frame`` with ``inset`` (a camera frame) enlarged into its top-left corner."""
    big = cv2.resize(inset, (inset.shape[1] * scale, inset.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    out = frame.copy()
    h, w = min(big.shape[0], out.shape[0]), min(big.shape[1], out.shape[1])
    out[:h, :w] = big[:h, :w]
    cv2.rectangle(out, (0, 0), (w - 1, h - 1), (255, 255, 255), 1)
    return out


def write_gif(frames: list[np.ndarray], path, fps: float = 10.0) -> Path:
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    path = Path(path)
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0, optimize=True
    )
    return path
