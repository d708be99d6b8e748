import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect, text

from slamdesk.store import Store, pack_array, unpack_array
from slamdesk.store.models import Base


def test_migrations_match_the_models(tmp_path):
    store = Store(tmp_path)
    with store.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    tables = set(inspect(store.engine).get_table_names())
    assert {"project", "recording", "job", "node", "edge", "loop_candidate", "landmark", "observation", "submap",
            "submap_tile", "cloud", "target", "measurement", "event", "alembic_version"} <= tables


def test_sqlite_is_in_wal_mode(tmp_path):
    store = Store(tmp_path)
    with store.engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1


def test_arrays_are_compressed_and_never_pickled():
    a = np.zeros((256, 256), np.uint32)
    a[10, 20] = 7
    blob = pack_array(a)
    assert len(blob) < a.nbytes / 50
    b = unpack_array(blob)
    assert b.dtype == a.dtype and np.array_equal(a, b)
    with pytest.raises(ValueError):
        pack_array(np.array([{"x": 1}], dtype=object))


def test_reopening_keeps_data(tmp_path):
    from slamdesk.store import models as m

    s1 = Store(tmp_path)
    with s1.session() as s:
        s.add(m.Project(name="kept"))
    s1.close()
    with Store(tmp_path).session() as s:
        assert s.query(m.Project).one().name == "kept"


@pytest.mark.parametrize("where", ["shared folder", "S3"])
def test_files_go_through_the_object_store_and_a_discarded_one_leaves_it(where, tmp_path, monkeypatch, request):
    """Two machines' data folders and one object store (a shared folder, or an S3 server): a
    folder written on one is read whole on the other; once discarded it is gone from both the
    writer's folder and the store, and a machine that never had it cannot fetch it any more."""
    if where == "S3":
        s3 = request.getfixturevalue("s3")
        for k, v in s3.env(f"t-{tmp_path.name}").items():
            monkeypatch.setenv(k, v)
        fs, root = s3.filesystem(), f"slamdesk/t-{tmp_path.name}"
    else:
        monkeypatch.setenv("SLAMDESK_OBJECTS", f"file://{tmp_path / 'objects'}")
        (tmp_path / "objects").mkdir()
        import fsspec

        fs, root = fsspec.filesystem("file"), str(tmp_path / "objects")
    a, b = Store(tmp_path / "a"), Store(tmp_path / "b")
    folder = a.path("recordings/r1")
    (folder / "scans").mkdir(parents=True)
    (folder / "recording.json").write_text('{"name": "r1"}')
    (folder / "scans" / "h.npy").write_bytes(b"\x00" * 1000)
    a.publish("recordings/r1")
    got = b.local("recordings/r1")
    assert (got / "recording.json").read_text() == '{"name": "r1"}' and (got / "scans" / "h.npy").stat().st_size == 1000
    assert not list(got.parent.glob("*.part-*"))  # fetched beside and renamed
    assert fs.exists(f"{root}/recordings/r1.whole") and fs.exists(f"{root}/recordings/r1/scans/h.npy")
    a.discard("recordings/r1")
    assert not folder.exists() and not fs.exists(f"{root}/recordings/r1/scans/h.npy")
    assert not fs.exists(f"{root}/recordings/r1.whole") and not fs.exists(f"{root}/recordings/r1/recording.json")
    c = Store(tmp_path / "c")
    assert not c.local("recordings/r1").exists()
    for s in (a, b, c):
        s.close()
