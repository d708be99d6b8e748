"""The native recording folder (documented in docs/recording-format.md).

    recording.json            metadata, stream descriptions, mounting and camera calibration
    horizontal.npz            timestamps [N] f8, ranges [N,B] f4 (NaN = no return), odom_poses [N,3]?
    vertical.npz              optional, same keys
    odometry.npz              optional: timestamps [M] f8, poses [M,3] f8
    cameras/<name>/index.csv  timestamp,file  (files beside it)
    ground_truth/trajectory.tum   optional: t x y z qx qy qz qw of the base at scan times
    ground_truth/targets.csv      optional: id,x,y,z

Writing then reading gives back exactly the same arrays (npz keeps the bits; JSON floats are
written with repr precision).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from contextlib import contextmanager
from dataclasses import replace
from typing import Any, Callable, Iterator

import numpy as np

from ..errors import InputError
from ..npz import NpzRowWindow, save_npz
from .paths import inside, safe_name
from .tum import read_tum, write_tum
from .model import Camera, CameraModel, CloudSource, GroundTruth, Odometry, Recording, ScanStream, ScanWindows, Target

FORMAT_NAME = "slamdesk-recording"
FORMAT_VERSION = 1


def is_recording_folder(path: Path) -> bool:
    return path.is_dir() and (path / "recording.json").is_file()


def _stream_meta(s: ScanStream) -> dict:
    return {
        "angle_min": s.angle_min,
        "angle_increment": s.angle_increment,
        "range_min": s.range_min,
        "range_max": s.range_max,
        "T_base_sensor": np.asarray(s.T_base_sensor, dtype=float).tolist(),
        "frame_id": s.frame_id,
        **({"layouts": np.asarray(s.layouts).tolist()} if s.layouts is not None else {}),
    }


def _save_stream(folder: Path, name: str, s: ScanStream) -> None:
    # no copy of what has the type already: an hour's ranges are 0.44 GiB a LiDAR
    arrays: dict[str, Any] = {"timestamps": s.timestamps.astype(np.float64, copy=False),
                              "ranges": s.ranges.astype(np.float32, copy=False)}
    if s.odom_poses is not None:
        arrays["odom_poses"] = s.odom_poses.astype(np.float64)
    if s.scan_layout is not None:
        arrays["scan_layout"] = s.scan_layout.astype(np.int64)
    save_npz(folder / f"{name}.npz", **arrays)


def write_recording_folder(rec: Recording, out: str | Path, copy_images: bool = True) -> Path:
    """Write `rec` as a native folder at `out` (atomically: a temporary folder renamed at the end)."""
    out = Path(out)
    if out.exists():
        raise InputError(out, "already exists; choose a new folder for the recording")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=out.parent))
    try:
        meta: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": rec.name,
            "source_format": rec.source_format,
            "metadata": rec.metadata,
            "horizontal": _stream_meta(rec.horizontal),
            "vertical": _stream_meta(rec.vertical) if rec.vertical else None,
            "odometry": rec.odometry is not None,
            "cameras": [],
            "ground_truth": None,
        }
        _save_stream(tmp, "horizontal", rec.horizontal)
        if rec.vertical:
            _save_stream(tmp, "vertical", rec.vertical)
        if rec.odometry is not None:
            save_npz(
                tmp / "odometry.npz",
                timestamps=rec.odometry.timestamps.astype(np.float64),
                poses=rec.odometry.poses.astype(np.float64),
            )
        for cam in rec.cameras:
            cdir = tmp / "cameras" / safe_name(cam.name, out / "recording.json", "camera name")
            cdir.mkdir(parents=True)
            rows = []
            for t, p in zip(cam.timestamps, cam.image_paths):
                p = Path(p)
                if copy_images:
                    shutil.copy2(p, cdir / p.name)
                rows.append((repr(float(t)), p.name))
            with open(cdir / "index.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["timestamp", "file"])
                w.writerows(rows)
            m = cam.model
            meta["cameras"].append({
                "name": cam.name,
                "model": {
                    "kind": m.kind, "width": m.width, "height": m.height, "fx": m.fx, "fy": m.fy,
                    "cx": m.cx, "cy": m.cy, "distortion": list(m.distortion),
                },
                "T_base_camera": np.asarray(cam.T_base_camera, dtype=float).tolist(),
            })
        if rec.ground_truth is not None:
            gt = rec.ground_truth
            gdir = tmp / "ground_truth"
            gdir.mkdir()
            write_tum(gdir / "trajectory.tum", gt.timestamps, gt.poses)
            # The TUM file is for other tools; the npz keeps the bits for an exact round trip.
            save_npz(gdir / "trajectory.npz", timestamps=gt.timestamps, poses=gt.poses)
            with open(gdir / "targets.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["id", "x", "y", "z"])
                for t in gt.targets:
                    w.writerow([t.id, repr(t.x), repr(t.y), repr(t.z)])
            meta["ground_truth"] = {"trajectory": "ground_truth/trajectory.tum",
                                    "targets": "ground_truth/targets.csv"}
        (tmp / "recording.json").write_text(json.dumps(meta, indent=2))
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _load_npz(path: Path, keys: tuple[str, ...], skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The arrays of an .npz, which must hold `keys`; those in `skip` are not read."""
    if not path.is_file():
        raise InputError(path, "is missing from the recording folder")
    inside(path.parent, path.name, path)  # a link to a file elsewhere is not part of the folder
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise InputError(path, f"has no array {missing[0]!r}")
            return {k: z[k] for k in z.files if k not in skip}
    except (ValueError, OSError, EOFError, zlib.error, zipfile.BadZipFile, NotImplementedError) as e:
        raise InputError(path, f"is not a readable .npz file: {e}") from e


def _layouts(path: Path, meta: dict, scan_layout, shape: tuple[int, ...]) -> dict:
    """A stream's scan layouts (layouts.py), checked against its ranges' shape."""
    table = meta.get("layouts")
    if table is None and scan_layout is None:
        return {}
    try:
        table = np.array(table, dtype=np.int64)
    except (TypeError, ValueError):
        raise InputError(path.parent / "recording.json", "layouts must be rows of three integers "
                         "(first beam, beam step, count)", field="layouts") from None
    if table.ndim != 2 or table.shape[1] != 3 or len(table) == 0 or (table[:, 1:] < 1).any() or \
            (table[:, 0] < 0).any() or (table[:, 0] + table[:, 1] * (table[:, 2] - 1) >= shape[1]).any():
        raise InputError(path.parent / "recording.json", f"layouts must be rows of (first beam >= 0, step >= 1, "
                         f"count >= 1) inside the {shape[1]} beams", field="layouts")
    if scan_layout is None or scan_layout.shape != (shape[0],) or scan_layout.dtype.kind not in "iu" or \
            scan_layout.min() < 0 or scan_layout.max() >= len(table):
        raise InputError(path, f"scan_layout must give each of the {shape[0]} scans one of the "
                               f"{len(table)} layouts", field="scan_layout")
    return {"layouts": table, "scan_layout": scan_layout.astype(np.int64)}


def _load_stream(folder: Path, name: str, meta, held: np.ndarray | None = None) -> ScanStream:
    """The stream; given `held` (scan indices), only those scans' ranges (ScanStream.held)."""
    path = folder / f"{name}.npz"
    if held is None:
        a = _load_npz(path, ("timestamps", "ranges"))
        return _stream(folder, name, meta, a, a["ranges"], a["ranges"].shape)
    header, read, close = _stream_rows(folder, name, meta)
    try:
        n = header.num_scans
        held = np.unique(np.asarray(held, np.int64))
        if len(held) and (held[0] < 0 or held[-1] >= n):
            raise InputError(path, f"has {n} scans; scan {int(held[-1] if held[-1] >= n else held[0])} was asked for")
        # decompressed 4,096 scans at a time, whichever of them are kept
        ranges = ScanWindows(header, header.timestamps, read).rows_of(held, 4096)
    finally:
        close()
    return replace(header, ranges=ranges, held=held)


def read_scan_windows(folder: str | Path, name: str = "horizontal") -> ScanWindows:
    """A scan stream of a recording folder read a window at a time (ScanWindows); close() it."""
    folder = Path(folder)
    mpath, meta = _read_meta(folder)
    with _wrong_fields(mpath):
        _check_format(mpath, meta)
        if not meta.get(name):
            raise InputError(mpath, f"has no {name} scan stream", field=name)
        return _stream_windows(folder, name, meta[name])


def _stream_windows(folder: Path, name: str, meta) -> ScanWindows:
    """A stream of the folder as windows read from its file (ScanWindows): only the ranges' header
    is read here; the file is opened once and read forward as the windows move."""
    header, read, close = _stream_rows(folder, name, meta)
    return ScanWindows(replace(header, timestamps=header.timestamps[:0], odom_poses=None, scan_layout=None),
                       header.timestamps, read, close)


def _stream_rows(folder: Path, name: str, meta) -> tuple[ScanStream, Callable[[int, int], np.ndarray],
                                                          Callable[[], None]]:
    """(the stream checked, every field read but its ranges, which hold no scans; read(j0, j1):
    scans j0..j1's ranges from the file, read forward; close())."""
    path = folder / f"{name}.npz"
    a = _load_npz(path, ("timestamps", "ranges"), skip=("ranges",))
    try:
        rows = NpzRowWindow(path, "ranges")
    except (ValueError, OSError, EOFError, zlib.error, zipfile.BadZipFile, NotImplementedError) as e:
        raise InputError(path, f"is not a readable .npz file: {e}") from e
    try:
        header = _stream(folder, name, meta, a, np.empty((0, rows.shape[1]), rows.dtype), rows.shape)
    except BaseException:
        rows.close()
        raise

    def read(j0: int, j1: int) -> np.ndarray:
        try:
            return rows.rows(j0, j1)
        except (ValueError, OSError, EOFError, zlib.error) as e:
            raise InputError(path, f"is not a readable .npz file: {e}") from e

    return header, read, rows.close


def _stream(folder: Path, name: str, meta, a: dict, ranges: np.ndarray, shape: tuple[int, ...]) -> ScanStream:
    """The stream described by meta, from its file's arrays `a`, checked; `shape`: its ranges' shape."""
    if not isinstance(meta, dict):
        raise InputError(folder / "recording.json", "expected an object describing the scan stream", field=name)
    path = folder / f"{name}.npz"
    t = a["timestamps"]
    if len(shape) != 2 or t.shape != (shape[0],):
        raise InputError(path, f"timestamps {t.shape} and ranges {tuple(shape)} do not match")
    try:
        return ScanStream(
            timestamps=t,
            ranges=ranges,
            angle_min=float(meta["angle_min"]),
            angle_increment=float(meta["angle_increment"]),
            range_min=float(meta["range_min"]),
            range_max=float(meta["range_max"]),
            T_base_sensor=np.array(meta["T_base_sensor"], dtype=np.float64),
            frame_id=meta.get("frame_id", ""),
            odom_poses=a.get("odom_poses"),
            **_layouts(path, meta, a.get("scan_layout"), shape),
        )
    except KeyError as e:
        raise InputError(folder / "recording.json", f"is missing {e.args[0]!r}", field=name) from None
    except (TypeError, ValueError) as e:
        raise InputError(folder / "recording.json", f"has a value of the wrong kind: {e}", field=name) from None


def read_recording_folder(folder: str | Path, vertical_scans: bool = True,
                          held_scans: np.ndarray | None = None) -> Recording:
    """The recording in a folder; with vertical_scans=False, without its vertical LiDAR (for the
    work that does not use it: the 2D stages of an hour's survey hold 0.47 GiB less). Given
    `held_scans` (scan indices), only those horizontal scans' ranges are read (ScanStream.held:
    the stages that use only the nodes' scans hold a fifth of an hour's 0.44 GiB)."""
    folder = Path(folder)
    mpath, meta = _read_meta(folder)
    with _wrong_fields(mpath):
        return _recording_from_meta(folder, mpath, meta, vertical_scans, held_scans)


def read_cloud_source(folder: str | Path) -> CloudSource:
    """What the cloud stage reads of a recording folder: the vertical LiDAR's scans as windows
    read from its file when asked for (never whole: 0.44 GiB an hour), and the cameras; not the
    horizontal LiDAR. Checked as read_recording_folder checks them. The vertical scans' file stays
    open while the source is referenced (closed with it)."""
    folder = Path(folder)
    mpath, meta = _read_meta(folder)
    with _wrong_fields(mpath):
        _check_format(mpath, meta)
        vertical = _stream_windows(folder, "vertical", meta["vertical"]) if meta.get("vertical") else None
        return CloudSource(name=meta.get("name", folder.name), vertical=vertical,
                           cameras=_read_cameras(folder, mpath, meta))


def _read_meta(folder: Path) -> tuple[Path, Any]:
    mpath = folder / "recording.json"
    try:
        inside(folder, "recording.json", mpath)
        return mpath, json.loads(mpath.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(mpath, "is missing: not a slamdesk recording folder") from None
    except UnicodeDecodeError as e:
        raise InputError(mpath, f"is not UTF-8 text: {e.reason}") from None
    except json.JSONDecodeError as e:
        raise InputError(mpath, f"is not valid JSON: {e.msg}", line=e.lineno) from None


@contextmanager
def _wrong_fields(mpath: Path) -> Iterator[None]:
    """A field of the wrong kind or missing deep inside recording.json: name the file and what was wrong."""
    try:
        yield
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        what = f"is missing {e.args[0]!r}" if isinstance(e, KeyError) else f"has a value of the wrong kind ({e})"
        raise InputError(mpath, what) from None


def _check_format(mpath: Path, meta) -> None:
    if not isinstance(meta, dict):
        raise InputError(mpath, "expected a JSON object")
    if meta.get("format") != FORMAT_NAME:
        raise InputError(mpath, f"expected format {FORMAT_NAME!r}, got {meta.get('format')!r}", field="format")
    if meta.get("version", 0) > FORMAT_VERSION:
        raise InputError(mpath, f"version {meta['version']} is newer than this slamdesk reads ({FORMAT_VERSION})", field="version")


def _read_cameras(folder: Path, mpath: Path, meta) -> list[Camera]:
    cameras = []
    for k, c in enumerate(meta.get("cameras") or []):
        name = safe_name(c.get("name"), mpath, f"cameras[{k}].name")
        cdir = folder / "cameras" / name
        ts, paths = [], []
        index = cdir / "index.csv"
        if not index.is_file():
            raise InputError(index, "is missing from the recording folder")
        index = inside(folder, f"cameras/{name}/index.csv", index)
        with open(index, newline="", encoding="utf-8", errors="replace") as f:
            for lineno, row in enumerate(csv.reader(f), 1):
                if lineno == 1:
                    continue
                if len(row) != 2:
                    raise InputError(index, "expected 2 fields: timestamp,file", line=lineno)
                try:
                    t = float(row[0])
                except ValueError:
                    raise InputError(index, f"timestamp {row[0]!r} is not a number", line=lineno) from None
                if not np.isfinite(t):
                    raise InputError(index, f"timestamp {row[0]!r} is not finite", line=lineno)
                ts.append(t)
                p = inside(cdir, row[1], index, line=lineno, field="file")
                if not p.is_file():
                    raise InputError(index, f"image {row[1]!r} does not exist", line=lineno)
                paths.append(p)
        m = c["model"]
        cameras.append(Camera(
            name=name,
            model=CameraModel(kind=m["kind"], width=int(m["width"]), height=int(m["height"]),
                              fx=m["fx"], fy=m["fy"], cx=m["cx"], cy=m["cy"], distortion=list(m["distortion"])),
            timestamps=np.array(ts, dtype=np.float64),
            image_paths=paths,
            T_base_camera=np.array(c["T_base_camera"], dtype=np.float64),
        ))
    return cameras


def _recording_from_meta(folder: Path, mpath: Path, meta, vertical_scans: bool = True,
                         held_scans: np.ndarray | None = None) -> Recording:
    _check_format(mpath, meta)
    if not meta.get("horizontal"):
        raise InputError(mpath, "has no horizontal scan stream", field="horizontal")
    horizontal = _load_stream(folder, "horizontal", meta["horizontal"], held_scans)
    vertical = _load_stream(folder, "vertical", meta["vertical"]) if meta.get("vertical") and vertical_scans else None
    odometry = None
    if meta.get("odometry"):
        a = _load_npz(folder / "odometry.npz", ("timestamps", "poses"))
        odometry = Odometry(a["timestamps"], a["poses"])
    cameras = _read_cameras(folder, mpath, meta)
    gt = None
    if meta.get("ground_truth"):
        gdir = folder / "ground_truth"
        if (gdir / "trajectory.npz").is_file():
            a = _load_npz(gdir / "trajectory.npz", ("timestamps", "poses"))
            gt_times, gt_poses = a["timestamps"], a["poses"]
        else:
            tum = inside(folder, "ground_truth/trajectory.tum", gdir / "trajectory.tum")
            if not tum.is_file():
                raise InputError(mpath, "names a ground truth, but ground_truth/trajectory.tum is missing",
                                 field="ground_truth")
            gt_times, gt_poses = read_tum(tum)
        targets = []
        tpath = gdir / "targets.csv"
        if tpath.is_file():
            inside(folder, "ground_truth/targets.csv", tpath)
            with open(tpath, newline="", encoding="utf-8", errors="replace") as f:
                for lineno, row in enumerate(csv.reader(f), 1):
                    if lineno == 1 or not row:
                        continue
                    try:
                        targets.append(Target(row[0], float(row[1]), float(row[2]), float(row[3])))
                    except (ValueError, IndexError):
                        raise InputError(tpath, "expected id,x,y,z with numeric x, y, z", line=lineno) from None
        gt = GroundTruth(gt_times, gt_poses, targets)
    return Recording(
        name=meta.get("name", folder.name),
        horizontal=horizontal,
        vertical=vertical,
        odometry=odometry,
        cameras=cameras,
        ground_truth=gt,
        source_format=meta.get("source_format", "folder"),
        metadata=meta.get("metadata", {}),
    )
