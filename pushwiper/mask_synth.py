"""Synthetic camera images of stains on a table, with their exact truth masks.

For testing and benchmarking the detector (:mod:`pushwiper.mask`) and for demos without
a camera.  The scene is a light table under an uneven light (linear gradient plus
vignette), with low-frequency table texture and Gaussian sensor noise; stains are smooth
random blobs or thick digits in a material colour with their own texture, anti-aliased
edges and small specular highlights (which belong to the stain in the truth mask).

Images are OpenCV BGR ``uint8`` (H, W, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pushwiper._validate import positive
from pushwiper.errors import InvalidInputError, UnknownNameError

#: Typical colours (B, G, R) under even light of the materials the paper uses.
STAIN_COLOURS_BGR: dict[str, tuple[int, int, int]] = {
    "ketchup": (30, 25, 175),
    "peanut_butter": (70, 130, 190),
    "dark_sauce": (25, 35, 55),  # black pepper / oyster sauce
}
#: A light grey-white table top (B, G, R).
TABLE_BGR: tuple[int, int, int] = (222, 226, 230)
_SUPERSAMPLE = 4


@dataclass(frozen=True)
class Scene:
    """A rendered scene.

    Attributes:
        image_bgr: (H, W, 3) uint8 camera image.
        truth: (H, W) bool, True where a stain covers at least half the pixel.
        materials: (H, W) int8 index into ``names`` per stain pixel, -1 on the table.
        names: material name of each index.
    """

    image_bgr: np.ndarray
    truth: np.ndarray
    materials: np.ndarray
    names: tuple[str, ...]


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Zero-mean, unit-peak low-frequency noise (bicubic upsampling of a coarse grid)."""
    import cv2

    coarse = rng.standard_normal((cells + 1, cells + 1)).astype(np.float32)
    up = cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return up / max(float(np.abs(up).max()), 1e-6)


def _blob_polygon(
    rng: np.random.Generator, centre: tuple[float, float], radius: float
) -> np.ndarray:
    """(M, 2) vertices of a smooth star-shaped blob (random low-order Fourier radius)."""
    t = np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False)
    r = np.ones_like(t)
    for k in range(2, 5):
        r += rng.uniform(0.0, 0.25 / (k - 1)) * np.cos(k * t + rng.uniform(0, 2 * np.pi))
    r *= radius
    return np.column_stack((centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)))


def render_scene(
    shape: tuple[int, int] = (480, 640),
    materials: tuple[str, ...] = ("ketchup", "peanut_butter", "dark_sauce"),
    *,
    seed: int = 0,
    light_seed: int | None = None,
    blobs_per_material: int = 2,
    digits: bool = True,
    radius_px: tuple[float, float] = (25.0, 55.0),
    light_gradient: float = 0.3,
    noise_sigma: float = 4.0,
    specular_spots: int = 4,
    table_bgr: tuple[int, int, int] = TABLE_BGR,
    colours: dict[str, tuple[int, int, int]] | None = None,
) -> Scene:
    """Render stains of the given materials on a table.

    Args:
        shape: (H, W) in pixels.
        materials: names from :data:`STAIN_COLOURS_BGR`; each gets ``blobs_per_material``
            blobs (and, with ``digits``, one thick digit for the first material).
        seed: RNG seed of the stains and the sensor noise (the scene is a pure function
            of its arguments).
        light_seed: RNG seed of the light direction and the table texture (None: ``seed``);
            scenes sharing it show the same table under the same light.
        radius_px: (min, max) mean blob radius [px].
        light_gradient: fractional illumination drop across the image (0 = even light).
        noise_sigma: Gaussian sensor noise standard deviation [grey levels].
        specular_spots: white highlights per blob (radius 1.5-3 px), part of the stain.
        table_bgr: table colour under full light.
        colours: extra or overriding material colours (B, G, R) by name.
    """
    import cv2

    h, w = (int(s) for s in shape)
    if h < 16 or w < 16:
        raise InvalidInputError(f"shape must be at least (16, 16), got {shape}")
    if not 0.0 <= light_gradient < 1.0:
        raise InvalidInputError(f"light_gradient must be in [0, 1), got {light_gradient}")
    positive(noise_sigma, "noise_sigma", allow_zero=True)
    palette = {**STAIN_COLOURS_BGR, **(colours or {})}
    for name in materials:
        if name not in palette:
            raise UnknownNameError(f"unknown material {name!r}; known: {', '.join(palette)}")
    rng = np.random.default_rng(seed)
    light_rng = np.random.default_rng(seed if light_seed is None else light_seed)
    ss = _SUPERSAMPLE
    u = (np.arange(w, dtype=np.float32) / w - 0.5)[None, :]  # (1, W)
    v = (np.arange(h, dtype=np.float32) / h - 0.5)[:, None]  # (H, 1)

    # illumination: linear gradient in a random direction plus a mild vignette
    ang = light_rng.uniform(0, 2 * np.pi)
    ramp = np.float32(np.cos(ang)) * u + np.float32(np.sin(ang)) * v + np.float32(0.5)
    vignette = (u * u + v * v) * np.float32(0.2)
    light = 1.0 - np.float32(light_gradient) * (np.clip(ramp, 0, 1) + vignette)
    table = (
        np.asarray(table_bgr, np.float32)
        * (1.0 + 0.02 * _smooth_noise(light_rng, (h, w), 8))[..., None]
    )
    img = table
    truth = np.zeros((h, w), bool)
    mat_idx = np.full((h, w), -1, np.int8)

    font = cv2.FONT_HERSHEY_SIMPLEX
    for mi, name in enumerate(materials):
        colour = np.asarray(palette[name], np.float32)
        for b in range(blobs_per_material + (1 if digits and mi == 0 else 0)):
            r = rng.uniform(*radius_px)
            c = (rng.uniform(r + 5, w - r - 5), rng.uniform(r + 5, h - r - 5))
            if b < blobs_per_material:
                poly = np.round(_blob_polygon(rng, c, r) * ss).astype(np.int32)
                lo_xy, hi_xy = poly.min(axis=0) // ss - 2, poly.max(axis=0) // ss + 3
            else:
                digit = str(rng.integers(0, 10))
                scale = h / 160.0
                thick = int(8 * scale) * ss
                org = np.array([int(c[0] - 20 * scale) * ss, int(c[1] + 25 * scale) * ss])
                (tw, th), base = cv2.getTextSize(digit, font, scale * ss, thick)
                lo_xy = (org - np.array([thick, th + thick])) // ss - 2
                hi_xy = (org + np.array([tw + thick, base + thick])) // ss + 3
            # render only the stain's bounding box (in output pixels, clipped to the image)
            x0, y0 = max(int(lo_xy[0]), 0), max(int(lo_xy[1]), 0)
            x1, y1 = min(int(hi_xy[0]), w), min(int(hi_xy[1]), h)
            bw, bh = x1 - x0, y1 - y0
            hi = np.zeros((bh * ss, bw * ss), np.uint8)
            offset = np.array([x0 * ss, y0 * ss])
            if b < blobs_per_material:
                cv2.fillPoly(hi, [poly - offset], 255, cv2.LINE_8)
            else:
                o = (int(org[0] - offset[0]), int(org[1] - offset[1]))
                cv2.putText(hi, digit, o, font, scale * ss, 255, thick)
            roi = (slice(y0, y1), slice(x0, x1))
            alpha = cv2.resize(hi, (bw, bh), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
            alpha = np.where(truth[roi], 0.0, alpha)  # earlier stains stay on top
            # stain texture: +-12 % brightness at low frequency, slight hue jitter
            tex = 1.0 + 0.12 * _smooth_noise(rng, (bh, bw), 4)
            stain = colour * rng.uniform(0.9, 1.1, 3).astype(np.float32) * tex[..., None]
            # specular highlights: small, nearly white, inside the stain
            core = alpha > 0.99
            ys, xs = np.nonzero(core)
            spec = np.zeros((bh, bw), np.float32)
            for _ in range(specular_spots if ys.size else 0):
                k = rng.integers(ys.size)
                cv2.circle(spec, (int(xs[k]), int(ys[k])), int(rng.integers(1, 4)), 1.0, -1)
            spec = cv2.GaussianBlur(spec, (3, 3), 0) * core
            stain = stain * (1 - spec[..., None]) + 250.0 * spec[..., None]
            img[roi] = img[roi] * (1 - alpha[..., None]) + stain * alpha[..., None]
            new = alpha >= 0.5
            truth[roi] |= new
            mat_idx[roi][new] = mi
    img *= light[..., None]
    img += rng.standard_normal((h, w, 3), dtype=np.float32) * np.float32(noise_sigma)
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return Scene(image, truth, mat_idx, tuple(materials))


def render_clean_table(
    shape: tuple[int, int] = (480, 640), *, light_seed: int = 0, seed: int = 12345, **kwargs
) -> np.ndarray:
    """The table and light of every ``render_scene(shape, light_seed=light_seed, ...)``
    without stains (its own sensor noise draw ``seed``, as a second photograph has)."""
    return render_scene(shape, (), seed=seed, light_seed=light_seed, **kwargs).image_bgr
