"""Arrays as bytes and files: .npz archives that np.load reads, deflated at level 1, not
numpy's 6 (the products are mostly float coordinates: higher levels cost time and hardly
shrink them); single arrays as zlib-compressed `.npy` bytes (the database's blobs). Never pickles."""

from __future__ import annotations

import io
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Iterator

import numpy as np


def pack_array(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return zlib.compress(buf.getvalue(), 6)


def unpack_array(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)


def save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """np.savez_compressed(path, **arrays), faster; `path` is taken as given (no .npz added)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, a in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.ascontiguousarray(np.asarray(a)), allow_pickle=False)


class NpzAppender:
    """An .npz archive (save_npz's format) written a chunk of rows at a time, for arrays larger
    than memory should hold: each array's rows go to a temporary file beside the archive, and
    close() writes the archive from them. `fields`: name -> (dtype, the shape of one row)."""

    def __init__(self, path: str | Path, **fields: tuple[np.dtype | type, tuple[int, ...]]):
        self.path = Path(path)
        self.fields = {name: (np.dtype(dt), tuple(shape)) for name, (dt, shape) in fields.items()}
        self.rows = 0
        self._parts = {name: tempfile.TemporaryFile(dir=self.path.parent) for name in self.fields}

    def append(self, **chunks: np.ndarray) -> None:
        """One chunk of rows of every array (as many rows of each)."""
        if set(chunks) != set(self.fields):
            raise ValueError(f"{self.path}: a chunk needs every one of {sorted(self.fields)}, got {sorted(chunks)}")
        n = {len(a) for a in chunks.values()}
        if len(n) != 1:
            raise ValueError(f"{self.path}: a chunk's arrays differ in length: {n}")
        for name, a in chunks.items():
            dt, shape = self.fields[name]
            a = np.ascontiguousarray(a, dt)
            if a.shape[1:] != shape:
                raise ValueError(f"{self.path}: {name} rows are {a.shape[1:]}, expected {shape}")
            self._parts[name].write(a.tobytes())
        self.rows += n.pop()

    def close(self) -> None:
        with zipfile.ZipFile(self.path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            for name, (dt, shape) in self.fields.items():
                part = self._parts[name]
                part.seek(0)
                with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array_header_2_0(f, {"descr": np.lib.format.dtype_to_descr(dt),
                                                             "fortran_order": False, "shape": (self.rows, *shape)})
                    shutil.copyfileobj(part, f, 16 << 20)
                part.close()

    def discard(self) -> None:
        for part in self._parts.values():
            part.close()


def _header(f) -> tuple[tuple[int, ...], bool, np.dtype]:
    major, _ = np.lib.format.read_magic(f)
    read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
    return read(f)


def npz_shape(path: str | Path, name: str) -> tuple[int, ...]:
    """The shape of array `name` in an .npz, from its header alone."""
    with zipfile.ZipFile(path) as zf, zf.open(f"{name}.npy") as f:
        return tuple(_header(f)[0])


def iter_npz_rows(path: str | Path, names: tuple[str, ...], rows: int = 1 << 20) -> Iterator[dict[str, np.ndarray]]:
    """The arrays `names` of an .npz, `rows` rows at a time (each chunk a dict of them), read
    without holding any whole array."""
    with zipfile.ZipFile(path) as zf:
        files, meta = {}, {}
        try:
            for name in names:
                f = files[name] = zf.open(f"{name}.npy")
                shape, fortran, dtype = _header(f)
                if fortran and len(shape) > 1:
                    raise ValueError(f"{path}: {name} is stored in Fortran order")
                meta[name] = (shape, dtype, dtype.itemsize * int(np.prod(shape[1:], dtype=np.int64)))
            total = {m[0][0] for m in meta.values()}
            if len(total) != 1:
                raise ValueError(f"{path}: the arrays {names} differ in length")
            n = total.pop()
            for start in range(0, n, rows):
                k = min(rows, n - start)
                yield {name: np.frombuffer(files[name].read(k * rb), dt).reshape((k, *shape[1:]))
                       for name, (shape, dt, rb) in meta.items()}
        finally:
            for f in files.values():
                f.close()
