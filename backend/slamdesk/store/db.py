"""Opening the store: an SQLAlchemy engine on SQLite (WAL) by default or any URL, migrated
to the latest schema by Alembic on open."""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from .objects import objects_from_env

MIGRATIONS = Path(__file__).parent / "migrations"
DB_FILE = "project.sqlite"
# where files to import by path are put (copied, mounted): the API imports from here only
INCOMING = "incoming"


def default_data_dir() -> Path:
    return Path(os.environ.get("SLAMDESK_DATA", "data")).resolve()


def database_url(data_dir: Path) -> str:
    return os.environ.get("SLAMDESK_DATABASE_URL") or f"sqlite:///{(data_dir / DB_FILE).as_posix()}"


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.close()


def make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})
        event.listen(engine, "connect", _sqlite_pragmas)
    else:
        engine = create_engine(url, pool_pre_ping=True)
    return engine


def alembic_config(url: str):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def migrate(engine: Engine, revision: str = "head") -> None:
    """Upgrade the schema. On SQLite, with foreign keys off while it runs: Alembic's batch mode
    copies a table and drops the old one, which with them on cascades into every row that
    refers to it (a span went with its targets' table). The keys are checked afterwards."""
    from alembic import command

    cfg = alembic_config(str(engine.url.render_as_string(hide_password=False)))
    sqlite = engine.url.get_backend_name() == "sqlite"
    with engine.connect() as conn:
        if sqlite:  # outside a transaction: SQLite ignores this pragma inside one
            conn.exec_driver_sql("PRAGMA foreign_keys=OFF")
            conn.commit()
        try:
            with conn.begin():
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, revision)
                if sqlite:
                    broken = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                    if broken:
                        raise RuntimeError(f"the schema upgrade would leave {len(broken)} rows pointing at "
                                           f"nothing (first: {tuple(broken[0])}); the database is left as it was")
        finally:
            if sqlite:
                conn.exec_driver_sql("PRAGMA foreign_keys=ON")
                conn.commit()


class Store:
    """The data folder: the database plus the files it references (recordings, clouds)."""

    def __init__(self, data_dir: str | Path | None = None, url: str | None = None, migrate_schema: bool = True):
        self.data_dir = Path(data_dir).resolve() if data_dir else default_data_dir()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        (self.data_dir / INCOMING).mkdir(exist_ok=True)
        self.url = url or database_url(self.data_dir)
        self.engine = make_engine(self.url)
        if migrate_schema:
            migrate(self.engine)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)
        self.objects = objects_from_env()

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A transaction: committed at the end, rolled back on any error."""
        s = self.sessions()
        try:
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            raise
        finally:
            s.close()

    def path(self, rel: str) -> Path:
        return self.data_dir / rel

    def local(self, rel: str) -> Path:
        """A file or folder of the data folder to read: fetched from the object store first if
        another machine wrote it (objects.py); the path either way."""
        p = self.data_dir / rel
        if self.objects is not None and not p.exists():
            self.objects.fetch(rel, p)
        return p

    def publish(self, rel: str) -> None:
        """Make a file or folder just written here readable on the other machines."""
        if self.objects is not None:
            self.objects.publish(self.data_dir / rel, rel)

    def discard(self, rel: str) -> None:
        """Remove a file or folder that is no longer wanted (a replaced cloud, an upload once
        imported, what a failed stage wrote) here and from the object store."""
        p = self.data_dir / rel
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        if self.objects is not None:
            self.objects.remove(rel)

    def relative(self, path: str | Path | None) -> str | None:
        """A path as the API shows it: relative to the data folder, or only its name if it lies
        elsewhere (an answer never tells a client where the server keeps its files)."""
        if path is None:
            return None
        p = Path(path)
        try:
            return p.resolve().relative_to(self.data_dir).as_posix()
        except ValueError:
            return p.name

    def database_files(self) -> list[Path]:
        """The database and SQLite's files beside it (WAL, shared memory, rollback journal)."""
        db = self.engine.url.database if self.engine.url.get_backend_name() == "sqlite" else None
        main = Path(db).resolve() if db and db != ":memory:" else self.data_dir / DB_FILE
        return [main, *(main.with_name(main.name + sfx) for sfx in ("-wal", "-shm", "-journal"))]

    def is_database_file(self, path: str | Path) -> bool:
        """True for the project's database or one of SQLite's files beside it, also through a
        link: a reader that opened and closed it would drop the server's locks on it."""
        p = Path(path)
        rp = p.resolve()
        for f in self.database_files():
            if rp == f.resolve():
                return True
            try:
                if rp.exists() and f.exists() and os.path.samefile(rp, f):  # a hard link
                    return True
            except OSError:
                pass
        return False

    def refuse_database(self, path: str | Path, shown: str, field: str) -> None:
        """An InputError if `path` is the database or one of its files (see is_database_file)."""
        if self.is_database_file(path):
            from ..errors import InputError

            raise InputError(shown, "is the project's database: it cannot be imported", field=field)

    def importable(self, raw: str) -> Path:
        """A path a client asked to import, checked without opening it: inside `incoming/` of
        the data folder (after links are followed), existing, and not the database."""
        from ..errors import InputError

        incoming = (self.data_dir / INCOMING).resolve()
        p = Path(raw)
        p = (p if p.is_absolute() else self.data_dir / p).resolve()
        self.refuse_database(p, raw, "path")
        if not p.is_relative_to(incoming):
            raise InputError(raw, f"is outside {INCOMING}/ of the data folder; put the recording in "
                                  f"{INCOMING}/ (copy or mount it there) and import {INCOMING}/<name>", field="path")
        if not p.exists():
            raise InputError(raw, "does not exist", field="path")
        return p

    def close(self) -> None:
        self.engine.dispose()
