"""Property-based fuzzing of every reader (Hypothesis): real logs, bags and folders, mutated.
Whatever the mutation, reading gives a Recording or an InputError that names the file, never
another exception, and stays within a time and memory bound."""

from __future__ import annotations

import json
import random
import re
import shutil
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bagtools import write_bag
from slamdesk.errors import InputError
from slamdesk.recording import Recording, read_recording
from slamdesk.recording.folder import write_recording_folder

TIME_BOUND_S = 20.0
MEMORY_BOUND = 300 << 20
FUZZ = settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck),
                database=None)
WORK = Path(tempfile.mkdtemp(prefix="slamdesk-fuzz-"))


@pytest.fixture(scope="module", autouse=True)
def _remove_work():
    yield
    shutil.rmtree(WORK, ignore_errors=True)


TOKENS = ["nan", "inf", "-inf", "-1", "0", "1e308", "-1e308", "abc", "", "99999999999", "0.5", "1e-320", "\x00",
          "ROBOTLASER1", "FLASER", "PARAM", "ODOM", "../../etc/passwd", "/etc/passwd"]


def _resident() -> tuple[int, int]:
    """(resident now, its peak since the last reset), bytes: what the reader really holds. An
    allocation a damaged header asks for but never fills (rosbags reads a declared size) costs
    address space, not memory, so tracemalloc's count would overstate it."""
    status = Path("/proc/self/status").read_text()
    get = lambda key: int(re.search(rf"{key}:\s+(\d+)", status).group(1)) << 10  # noqa: E731
    return get("VmRSS"), get("VmHWM")


def _read_checked(path: Path, source_files: set[str], **options) -> None:
    Path("/proc/self/clear_refs").write_text("5")  # resets the peak to the current size
    before, _ = _resident()
    t0 = time.perf_counter()
    try:
        rec = read_recording(path, **options)
        assert isinstance(rec, Recording)
    except InputError as e:
        assert any(e.path.startswith(f) for f in source_files), f"error names {e.path!r}, not the input: {e}"
    assert time.perf_counter() - t0 < TIME_BOUND_S
    growth = _resident()[1] - before
    assert growth < MEMORY_BOUND, f"resident memory grew by {growth / 2**20:.0f} MiB"


# -- CARMEN ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def carmen_lines(intel_lines):
    return intel_lines[:120]


@st.composite
def mutated_lines(draw, lines):
    lines = list(lines)
    for _ in range(draw(st.integers(1, 4))):
        k = draw(st.integers(0, len(lines) - 1))
        fields = lines[k].split()
        how = draw(st.sampled_from(["field", "drop", "truncate", "duplicate", "swap", "bytes"]))
        if how == "field" and fields:
            i = draw(st.integers(0, len(fields) - 1))
            fields[i] = draw(st.sampled_from(TOKENS) | st.text(max_size=6))
            lines[k] = " ".join(fields) + "\n"
        elif how == "drop" and fields:
            i = draw(st.integers(0, len(fields) - 1))
            lines[k] = " ".join(fields[:i] + fields[i + 1:]) + "\n"
        elif how == "truncate":
            lines = lines[:k] + [lines[k][: draw(st.integers(0, len(lines[k])))]]
            break
        elif how == "duplicate":
            lines.insert(k, lines[k])
        elif how == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], lines[k]
        else:
            lines[k] = draw(st.binary(max_size=40)).decode("latin-1") + "\n"
    return "".join(lines)


@pytest.mark.parametrize("compress", ["plain", "bz2"])
def test_carmen_reader_on_mutated_intel_logs(carmen_lines, compress):
    import bz2

    @FUZZ
    @given(text=mutated_lines(carmen_lines))
    def check(text):
        path = WORK / f"fuzz.{compress}.clf"
        data = text.encode("utf-8", errors="replace")
        path.write_bytes(bz2.compress(data) if compress == "bz2" else data)
        _read_checked(path, {str(path)})

    check()


# -- the native folder -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def folder_source(office):
    """A small real recording folder: the simulated office loop's first seconds, with images."""
    rec = read_recording(office)
    n = 40
    rec.horizontal.timestamps, rec.horizontal.ranges = rec.horizontal.timestamps[:n], rec.horizontal.ranges[:n]
    if rec.vertical is not None:
        rec.vertical.timestamps, rec.vertical.ranges = rec.vertical.timestamps[:n], rec.vertical.ranges[:n]
    for cam in rec.cameras:
        cam.timestamps, cam.image_paths = cam.timestamps[:3], cam.image_paths[:3]
    rec.ground_truth = None
    return write_recording_folder(rec, WORK / "folder-source")


JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8)
                           | st.sampled_from(["../../etc/passwd", "/etc/passwd", "..", "pano"]),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                           max_leaves=6)


def _paths_in(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield prefix + (k,)
            yield from _paths_in(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield prefix + (i,)
            yield from _paths_in(v, prefix + (i,))


@st.composite
def folder_mutation(draw, meta: dict, index_text: str, npz_sizes: dict):
    meta = json.loads(json.dumps(meta))
    what = draw(st.sampled_from(["json", "json", "index", "npz", "raw-json"]))
    if what == "json":
        paths = list(_paths_in(meta))
        where = draw(st.sampled_from(paths))
        parent = meta
        for key in where[:-1]:
            parent = parent[key]
        if draw(st.booleans()):
            parent[where[-1]] = draw(JSON_VALUES)
        elif isinstance(parent, dict):
            del parent[where[-1]]
        return ("recording.json", json.dumps(meta).encode())
    if what == "raw-json":
        raw = json.dumps(meta).encode()
        k = draw(st.integers(0, len(raw)))
        return ("recording.json", raw[:k] + draw(st.binary(max_size=8)))
    if what == "index":
        lines = index_text.splitlines()
        k = draw(st.integers(0, len(lines) - 1))
        lines[k] = draw(st.sampled_from(TOKENS + ["1.0,../../../etc/passwd", "1.0,/etc/passwd", "nan,x.png", "1,2,3"])
                        | st.text(max_size=20))
        return ("index.csv", "\n".join(lines).encode())
    name = draw(st.sampled_from(sorted(npz_sizes)))
    k = draw(st.integers(0, npz_sizes[name]))
    return (name, draw(st.binary(max_size=16)) + b"PK" * draw(st.integers(0, 3)), k)


def test_folder_reader_on_mutated_folders(folder_source):
    meta = json.loads((folder_source / "recording.json").read_text())
    cam = meta["cameras"][0]["name"]
    index_text = (folder_source / "cameras" / cam / "index.csv").read_text()
    npz_sizes = {p.name: p.stat().st_size for p in folder_source.glob("*.npz")}

    @FUZZ
    @given(mutation=folder_mutation(meta, index_text, npz_sizes))
    def check(mutation):
        target = WORK / "folder-mutated"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(folder_source, target)
        if mutation[0] == "recording.json":
            (target / "recording.json").write_bytes(mutation[1])
        elif mutation[0] == "index.csv":
            (target / "cameras" / cam / "index.csv").write_bytes(mutation[1])
        else:
            name, junk, k = mutation
            data = (target / name).read_bytes()
            (target / name).write_bytes(data[:k] + junk + data[k + len(junk):])
        _read_checked(target, {str(target)})

    check()


# -- ROS bags --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bags():
    """A ROS 1 bag file and a ROS 2 bag folder (its .db3 is the file mutated)."""
    ros1 = WORK / "source.bag"
    write_bag(ros1, ros1=True, n_scans=12)
    ros2 = WORK / "source-ros2"
    write_bag(ros2, ros1=False, n_scans=12)
    return {"ros1": ros1, "ros2": ros2}


@pytest.mark.parametrize("kind", ["ros1", "ros2"])
def test_rosbag_reader_on_mutated_bags(bags, kind):
    source = bags[kind]
    member = source if kind == "ros1" else next(source.glob("*.db3"))
    original = member.read_bytes()
    n = len(original)

    @settings(FUZZ, max_examples=150 if kind == "ros1" else 60)
    @given(seed=st.integers(0, 2**63))
    def check(seed):
        # edits spread evenly over the file (Hypothesis' own draws favour small values: the header)
        rnd = random.Random(seed)
        data = bytearray(original)
        for _ in range(rnd.randint(1, 4)):
            at, size = rnd.randrange(n), rnd.randint(1, 8)
            # mostly overwritten in place (offsets stay right, the records behind them are read)
            cut = size if rnd.random() < 0.8 else rnd.randint(0, 8)
            data[at:at + cut] = bytes(rnd.randrange(256) for _ in range(size))
        if rnd.random() < 0.2:
            data = data[:rnd.randrange(n)]
        if kind == "ros1":
            path = WORK / "mutated.bag"
            path.write_bytes(bytes(data))
        else:
            path = WORK / "mutated-ros2"
            shutil.rmtree(path, ignore_errors=True)
            shutil.copytree(source, path)
            (path / member.name).write_bytes(bytes(data))
        images = WORK / "mutated-images"
        shutil.rmtree(images, ignore_errors=True)
        _read_checked(path, {str(path)}, image_dir=images)

    check()
