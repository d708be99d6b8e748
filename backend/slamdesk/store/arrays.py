"""Arrays in the database: `.npy` bytes, zlib-compressed. Never pickles."""

from __future__ import annotations

import io
import zlib

import numpy as np


def pack_array(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return zlib.compress(buf.getvalue(), 6)


def unpack_array(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)
