"""Writing .npz archives that np.load reads: deflated at level 1, not numpy's 6 (the products
are mostly float coordinates: higher levels cost time and hardly shrink them)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """np.savez_compressed(path, **arrays), faster; `path` is taken as given (no .npz added)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, a in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(np.asarray(a)), allow_pickle=False)
