"""Surface textures: procedural (a style and a seed) or from an image file. Each texture is an
RGB image that repeats every `tile_size` metres of surface."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ...errors import InputError
from .world import Appearance

SIZE = 256


def make_texture(a: Appearance, base_dir: Path | None = None) -> np.ndarray:
    """[SIZE, SIZE, 3] uint8 RGB; the same appearance always gives the same pixels."""
    if a.kind == "image":
        assert a.image is not None  # Appearance's validator: an image kind names its file
        p = Path(a.image)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(p, "cannot be read as an image (appearance texture)")
        return cv2.resize(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), (SIZE, SIZE), interpolation=cv2.INTER_AREA)
    rng = np.random.default_rng(a.seed)
    base = np.array(a.colour, np.float64)
    img = np.empty((SIZE, SIZE, 3))
    img[:] = base
    if a.style == "plain":
        img += rng.normal(0, 2.0, (SIZE, SIZE, 1))
    elif a.style == "noise":
        blur = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)).astype(np.float32), (0, 0), 3)
        img += (blur / (np.abs(blur).max() + 1e-9) * 60)[..., None]
    elif a.style == "tiles":
        yy, xx = np.mgrid[0:SIZE, 0:SIZE]
        grout = ((xx % (SIZE // 2)) < 4) | ((yy % (SIZE // 2)) < 4)
        img[grout] = base * 0.6
        img += rng.normal(0, 6.0, (SIZE, SIZE, 1))
    elif a.style == "bricks":
        yy, xx = np.mgrid[0:SIZE, 0:SIZE]
        row = yy // 32
        mortar = (yy % 32 < 4) | (((xx + (row % 2) * 32) % 64) < 4)
        shade = rng.uniform(0.75, 1.15, (SIZE // 32 + 1, SIZE // 64 + 2))
        img *= shade[row, (xx + (row % 2) * 32) // 64][..., None]
        img[mortar] = (200, 200, 195)
    elif a.style in ("posters", "shopfront"):
        n = 14 if a.style == "posters" else 6
        for _ in range(n):
            w, h = rng.integers(24, 96, 2)
            x, y = rng.integers(0, SIZE - w), rng.integers(0, SIZE - h)
            colour = rng.integers(20, 235, 3)
            img[y:y + h, x:x + w] = colour
            # inner marks: corners and blobs for feature detectors
            for _ in range(rng.integers(2, 6)):
                iw, ih = rng.integers(4, max(5, w // 2)), rng.integers(4, max(5, h // 2))
                ix, iy = x + rng.integers(0, w - iw), y + rng.integers(0, h - ih)
                img[iy:iy + ih, ix:ix + iw] = rng.integers(0, 255, 3)
        if a.style == "shopfront":  # a glass window and a sign band
            img[int(SIZE * 0.35):int(SIZE * 0.9), int(SIZE * 0.1):int(SIZE * 0.9)] = (70, 90, 110)
            img[int(SIZE * 0.05):int(SIZE * 0.2), :] = base
            for i in range(6):
                img[int(SIZE * 0.08):int(SIZE * 0.17), 20 + 38 * i: 44 + 38 * i] = rng.integers(150, 255, 3)
    return np.clip(img, 0, 255).astype(np.uint8)
