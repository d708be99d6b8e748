"""Arrays as bytes and files: .npz archives that np.load reads, each array deflated at level 1
(not numpy's 6: higher levels cost time and hardly shrink float coordinates) where that shrinks
it by a fifth or more, stored as it is where not; single arrays as zlib-compressed `.npy` bytes
(the database's blobs). Never pickles."""

from __future__ import annotations

import io
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import IO, Callable, Iterator

import numpy as np


def pack_array(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return zlib.compress(buf.getvalue(), 6)


def unpack_array(blob: bytes) -> np.ndarray:
    return np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)


# Deflate where a sample of a member's bytes shrinks to this fraction or less. A cloud's float64
# coordinates and a scan's float32 ranges shrink by 12-14% at level 1, for most of the time the
# whole archive takes to write (the office loop's cloud: 1.4 s of its 1.9 s) and again to read;
# indices, flags and colours shrink by half or more.
DEFLATE_BELOW = 0.8
SAMPLE_BYTES = 1 << 18  # each of the four samples spread over a member


def _deflates(read_at: Callable[[int, int], bytes], nbytes: int) -> bool:
    """Whether deflate shrinks a member of `nbytes` (read_at(offset, n) gives its bytes) to
    DEFLATE_BELOW or less, judged on four samples spread over it."""
    if nbytes <= 4 * SAMPLE_BYTES:
        sample = read_at(0, nbytes)
    else:
        step = (nbytes - SAMPLE_BYTES) // 3
        sample = b"".join(read_at(i * step, SAMPLE_BYTES) for i in range(4))
    return len(zlib.compress(sample, 1)) <= DEFLATE_BELOW * max(len(sample), 1)


def _member(zf: zipfile.ZipFile, name: str, deflate: bool) -> IO[bytes]:
    """A member of `zf` (opened to deflate at level 1) to write, deflated or stored."""
    if deflate:
        return zf.open(name, "w", force_zip64=True)
    info = zipfile.ZipInfo(name)
    info.compress_type = zipfile.ZIP_STORED
    return zf.open(info, "w", force_zip64=True)


def save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """np.savez_compressed(path, **arrays), faster; `path` is taken as given (no .npz added)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, a in arrays.items():
            a = np.ascontiguousarray(np.asarray(a))
            raw = a.reshape(-1).view(np.uint8) if a.size and not a.dtype.hasobject else np.empty(0, np.uint8)
            deflate = len(raw) == 0 or _deflates(lambda i, n: raw[i: i + n].tobytes(), len(raw))
            with _member(zf, f"{name}.npy", deflate) as f:
                np.lib.format.write_array(f, a, allow_pickle=False)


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
                nbytes = part.seek(0, 2)
                deflate = nbytes == 0 or _deflates(lambda i, n: (part.seek(i), part.read(n))[1], nbytes)
                part.seek(0)
                with _member(zf, f"{name}.npy", deflate) as f:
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


class NpzRowWindow:
    """A 2-D array of an .npz read a window of rows at a time, for work that walks a long array
    once and must not hold it whole (the cloud stage's vertical scans: 0.44 GiB an hour).
    rows(j0, j1) gives a copy of rows j0..j1; windows that move forward (neither end goes back)
    decompress each byte once and hold only the window; one that moves back reads the member
    again from its start. Use it as a context manager, or close() it."""

    def __init__(self, path: str | Path, name: str):
        self.path, self.name = Path(path), name
        self._zf = zipfile.ZipFile(self.path)
        self._f: IO[bytes] | None = None
        try:
            self._open()
        except BaseException:
            self._zf.close()
            raise

    def _open(self) -> None:
        if self._f is not None:
            self._f.close()
        f = self._f = self._zf.open(f"{self.name}.npy")
        shape, fortran, dtype = _header(f)
        if len(shape) != 2 or (fortran and shape[1] > 1) or dtype.hasobject:
            raise ValueError(f"{self.path}: {self.name} is not a 2-D array of numbers in C order "
                             f"(shape {shape}, dtype {dtype})")
        self.shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        self.dtype = dtype
        self._row_bytes = dtype.itemsize * self.shape[1]
        self._start = 0  # the window held: rows [_start, _start + len(_held)), next in the stream after it
        self._held = np.empty((0, self.shape[1]), dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def _read(self, k: int) -> np.ndarray:
        assert self._f is not None
        data = self._f.read(k * self._row_bytes)
        if len(data) != k * self._row_bytes:
            raise ValueError(f"{self.path}: {self.name} ends before its {self.shape[0]} rows")
        return np.frombuffer(data, self.dtype).reshape(k, self.shape[1])

    def rows(self, j0: int, j1: int) -> np.ndarray:
        n = self.shape[0]
        j0, j1 = max(0, min(j0, n)), max(0, min(j1, n))
        j1 = max(j0, j1)
        if j0 < self._start:
            self._open()
        end = self._start + len(self._held)
        if j0 >= end:  # nothing held is wanted: skip to j0 a bounded chunk at a time
            while end < j0:
                k = min(j0 - end, max(1, (16 << 20) // max(1, self._row_bytes)))
                self._read(k)
                end += k
            self._start, self._held = j0, self._held[:0]
        else:
            self._held, self._start = self._held[j0 - self._start:], j0
        if j1 > end:
            self._held = np.concatenate([self._held, self._read(j1 - end)])
        return self._held[: j1 - j0].copy()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self._zf.close()

    def __enter__(self) -> "NpzRowWindow":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
