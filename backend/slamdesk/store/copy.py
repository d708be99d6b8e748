"""One store's database copied into another, e.g. an embedded SQLite into the PostgreSQL that
the cluster's API and workers share: the target migrated to the same schema, every table copied
in the order of the foreign keys in one transaction (a failed copy leaves the target empty),
the id sequences moved past the copied ids."""

from __future__ import annotations

from datetime import timezone

from sqlalchemy import DateTime, Integer, func, select, text
from sqlalchemy.engine import Engine

from ..errors import InputError
from .db import migrate
from .models import Base

BATCH = 2000


def _revision(engine: Engine) -> str | None:
    with engine.connect() as c:
        try:
            return c.exec_driver_sql("select version_num from alembic_version").scalar()
        except Exception:
            return None


def copy_database(source: Engine, target: Engine, shown: str = "the target database") -> dict[str, int]:
    """Copy every row of `source` into `target`, which must hold no rows yet. Both end at the
    latest schema. Returns the rows copied per table."""
    migrate(source)
    migrate(target)
    if _revision(source) != _revision(target):
        raise InputError(shown, f"its schema is at {_revision(target)}, the source's at {_revision(source)}")
    tables = Base.metadata.sorted_tables
    copied: dict[str, int] = {}
    with target.begin() as dst, source.connect() as src:
        for table in tables:
            if dst.execute(select(func.count()).select_from(table)).scalar():
                raise InputError(shown, f"table {table.name} already holds rows: copy into an empty database only")
        for table in tables:
            # SQLite keeps no time zone: its times were written in UTC (models.utcnow)
            zoned = [c.name for c in table.columns if isinstance(c.type, DateTime) and c.type.timezone]
            n = 0
            rows = src.execution_options(yield_per=BATCH).execute(select(table))
            for part in rows.partitions(BATCH):
                values = [dict(r._mapping) for r in part]
                for v in values:
                    for name in zoned:
                        if v[name] is not None and v[name].tzinfo is None:
                            v[name] = v[name].replace(tzinfo=timezone.utc)
                dst.execute(table.insert(), values)
                n += len(values)
            copied[table.name] = n
        if target.url.get_backend_name() == "postgresql":
            # inserted ids do not move a serial column's sequence: the next insert would collide
            for table in tables:
                if "id" in table.columns and isinstance(table.columns["id"].type, Integer):
                    dst.execute(text(f"select setval(pg_get_serial_sequence('{table.name}', 'id'), "
                                     f"coalesce((select max(id) from \"{table.name}\"), 0) + 1, false)"))
    return copied
