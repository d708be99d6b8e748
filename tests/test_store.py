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
