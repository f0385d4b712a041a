"""Engine, sessions and migrations."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any, cast

from alembic import command
from alembic.config import Config
from sqlalchemy import CursorResult, Engine, Executable, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from service.files import open_private, private_folder

MIGRATIONS = Path(__file__).resolve().parents[2] / "migrations"


def make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.close()

        return engine
    return create_engine(url, pool_pre_ping=True)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade_to_head(url: str) -> None:
    command.upgrade(alembic_config(url), "head")


def prepare_data_dir(data_dir: Path, url: str) -> list[str]:
    """The data directory (0700) and the SQLite database file (0600), made where missing, so
    that other users of the machine cannot read the key hashes, the audit log and the
    results; SQLite gives its -wal and -shm files the database file's mode. Returns a
    warning for each existing one that others may read (it is left as it is)."""
    from sqlalchemy.engine import make_url

    private_folder(data_dir)
    paths = [data_dir]
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
        database = Path(parsed.database)
        if not database.exists():
            os.close(open_private(database))  # an empty database
        paths += [database, *(Path(f"{database}{end}") for end in ("-wal", "-shm"))]
    return [
        f"{path} can be read by other users of this machine (mode "
        f"{stat.S_IMODE(path.stat().st_mode):o}); chmod {'700' if path.is_dir() else '600'} it"
        for path in paths
        if path.exists() and path.stat().st_mode & 0o077
    ]


def printable_url(url: str) -> str:
    """The URL with its password masked, for logs and the terminal."""
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def backup_sqlite(url: str, target: Path) -> None:
    """A consistent copy of a live SQLite database, by SQLite's online backup API.

    The copy is taken page by page inside SQLite, so writers may go on meanwhile; it holds
    a state the database was in at one moment (WAL included). PostgreSQL: use pg_dump.
    """
    import sqlite3

    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or not parsed.database:
        raise ValueError(
            f"only SQLite files can be backed up here; for {parsed.drivername} use pg_dump"
        )
    if target.exists():
        raise FileExistsError(f"{target} exists; choose a new file")
    if not Path(parsed.database).exists():
        raise FileNotFoundError(f"no database at {parsed.database}")
    source = sqlite3.connect(f"file:{parsed.database}?mode=ro", uri=True)
    # Made 0600 before SQLite opens it: the copy holds keys' hashes and the audit log (its
    # journal files take its mode).
    os.close(open_private(target, exclusive=True))
    copy = sqlite3.connect(target)
    try:
        with copy:
            source.backup(copy)
    finally:
        copy.close()
        source.close()


def changed(session: Session, statement: Executable) -> CursorResult[Any]:
    """Run an UPDATE; its result says how many rows it changed (`rowcount`)."""
    return cast(CursorResult[Any], session.execute(statement))
