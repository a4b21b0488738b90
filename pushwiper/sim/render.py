"""Headless pygame frames of the proxy: table, film, blobs, sponge rectangles.

pygame is imported inside :func:`render_frame` only, with ``SDL_VIDEODRIVER=dummy`` so
no display is needed.  The stain layers are composed in numpy (the same masks that are
scored), pygame draws the sponge outlines: blue at the start and green at the end of the
last stroke (as in the paper's figures), grey while the sponge is pressed.
"""

from __future__ import annotations

import os

import numpy as np

from pushwiper.stroke import sponge_corners

TABLE_RGB = (236, 234, 226)
START_RGB = (30, 80, 230)
END_RGB = (20, 170, 60)
PRESSED_RGB = (90, 90, 90)


def _pygame():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    return pygame


def compose_rgb(env) -> np.ndarray:
    """(H, W, 3) uint8: table colour, film shaded by thickness, blobs in the material colour."""
    w = env.world
    h, wd = env.config.image_shape
    fc = env.config.film_cell_px
    img = np.empty((h, wd, 3), np.float32)
    img[:] = TABLE_RGB
    color = np.asarray(env.material.color_rgb, np.float32)
    thick = w.film / w.grid.cell_area_m2
    alpha = np.clip(thick / (4.0 * env.config.film_visible_m), 0.0, 1.0) * 0.75
    alpha[w.film_visible()] = np.maximum(alpha[w.film_visible()], 0.35)
    alpha = np.repeat(np.repeat(alpha, fc, axis=0), fc, axis=1)[:, :, None]
    img = img * (1 - alpha) + color * alpha
    blobs = w.blob_mask()
    img[blobs] = color * 0.8
    return np.clip(img, 0, 255).astype(np.uint8)


def render_frame(env) -> np.ndarray:
    """RGB uint8 (H, W, 3) frame of ``env`` (a :class:`~pushwiper.sim.StainEnv`)."""
    pygame = _pygame()
    rgb = compose_rgb(env)
    surf = pygame.surfarray.make_surface(np.ascontiguousarray(rgb.transpose(1, 0, 2)))
    frame = env.frame
    sponge = env.config.sponge

    def poly(pose: np.ndarray, colour: tuple[int, int, int], width: int) -> None:
        uv = frame.metres_to_pixels(sponge_corners(pose[0], pose[1], pose[2], sponge))
        pygame.draw.polygon(surf, colour, [tuple(p) for p in uv.tolist()], width)

    if env.world.sponge_pressed:
        poly(np.asarray(env.world._pose_t), PRESSED_RGB, 3)
    elif env.last_stroke is not None:
        start, end = env.last_stroke
        poly(start, START_RGB, 3)
        poly(end, END_RGB, 3)
    out = pygame.surfarray.array3d(surf).transpose(1, 0, 2)
    return np.ascontiguousarray(out, dtype=np.uint8)
