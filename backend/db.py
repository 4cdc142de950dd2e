"""Database engines and migrations: SQLite done right, Postgres with the same code.

SQLite: WAL so readers never block the writer, a busy timeout so writers queue
instead of failing, and ``BEGIN IMMEDIATE`` for write transactions so two writers never both
hold a read lock and deadlock upgrading it ("database is locked"). pysqlite's own transaction
handling is switched off so these BEGINs are ours. The schema is migrated once, under a file
lock (SQLite) or an advisory lock (Postgres), before anything else touches the database.
"""

from __future__ import annotations

import contextlib
import fcntl
import sqlite3
from collections.abc import Iterator
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, OperationalError

from trainer.files import no_space

MIGRATIONS = Path(__file__).parent / "migrations"
BUSY_TIMEOUT_MS = 30_000
_PG_LOCK = 0x415641  # "AVA": advisory lock id for migrations


class StoreError(RuntimeError):
    """The database cannot be used; the message says which one and why."""


def sqlite_path(url: str) -> Path | None:
    """The file of a SQLite URL (plain or ``file:...?uri=true`` form); None if not a file."""
    u = make_url(url)
    if u.get_backend_name() != "sqlite" or not u.database or u.database == ":memory:":
        return None
    database = u.database
    if database.startswith("file:"):
        database = database[len("file:") :].split("?", 1)[0]
    return Path(database)


def absolute_url(url: str) -> str:
    """The URL with a relative SQLite file made absolute, for processes started elsewhere."""
    u = make_url(url)
    path = sqlite_path(url)
    if path is None or path.is_absolute() or u.database.startswith("file:"):
        return url
    return u.set(database=str(path.resolve())).render_as_string(hide_password=False)


def make_engine(url: str) -> Engine:
    """An engine for ``url`` with the SQLite pragmas and write-transaction handling."""
    try:
        u = make_url(url)
    except ArgumentError:
        raise StoreError(f"AVNAV_DATABASE_URL={url!r} is not a database URL") from None
    backend = u.get_backend_name()
    if backend == "sqlite":
        path = sqlite_path(url)
        if path is not None and path.parent and not path.parent.exists():
            raise StoreError(f"database {path}: folder {path.parent} does not exist")
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _connect(dbapi_connection, _record):
            dbapi_connection.isolation_level = None  # we emit BEGIN ourselves
            cursor = dbapi_connection.cursor()
            cursor.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.close()

        @event.listens_for(engine, "begin")
        def _begin(conn):
            immediate = conn.get_execution_options().get("avnav_write", False)
            conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

        return engine
    if backend == "postgresql":
        if u.drivername == "postgresql":
            u = u.set(drivername="postgresql+psycopg")
        return create_engine(u, pool_pre_ping=True)
    raise StoreError(f"AVNAV_DATABASE_URL={url!r}: only sqlite and postgresql are supported")


def writer(engine: Engine) -> Engine:
    """The same engine, with write transactions (BEGIN IMMEDIATE on SQLite)."""
    return engine.execution_options(avnav_write=True)


def describe_error(url: str, exc: BaseException) -> str:
    """A one-line explanation of why a database cannot be opened or written."""
    message = str(getattr(exc, "orig", exc))
    path = sqlite_path(url)
    where = f"database {path}" if path else f"database {make_url(url).render_as_string()}"
    lowered = message.lower()
    if "database or disk is full" in lowered and path is not None:
        return no_space(path)  # as a full disk under a run folder says it
    if "file is not a database" in lowered or "malformed" in lowered:
        return f"{where} is not a SQLite database or is corrupt ({message}); move it away"
    if "readonly" in lowered or "read-only" in lowered:
        return f"{where} is read-only ({message}); check the file's permissions"
    if "unable to open" in lowered:
        return f"{where} cannot be opened ({message})"
    return f"{where}: {message}"


def _alembic_config() -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    return cfg


def head_revision() -> str:
    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


@contextlib.contextmanager
def _migration_lock(engine: Engine, url: str) -> Iterator[None]:
    path = sqlite_path(url)
    if path is not None:
        with open(path.with_name(path.name + ".migrate.lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            yield
        return
    if engine.dialect.name == "postgresql":
        with engine.connect() as conn:
            conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": _PG_LOCK})
            try:
                yield
            finally:
                conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": _PG_LOCK})
        return
    yield


def migrate(engine: Engine, url: str, revision: str = "head") -> None:
    """Create or upgrade the schema to ``revision``, once, whoever else is starting."""
    try:
        with _migration_lock(engine, url):
            if revision == "head" and current_revision(engine) == head_revision():
                return
            cfg = _alembic_config()
            with writer(engine).begin() as conn:
                cfg.attributes["connection"] = conn
                command.upgrade(cfg, revision)
    except (OperationalError, DBAPIError, sqlite3.DatabaseError) as exc:
        raise StoreError(describe_error(url, exc)) from None
    except PermissionError as exc:
        raise StoreError(f"database {url}: {exc}") from None


def open_engine(url: str) -> Engine:
    """An engine on a migrated database (created on first use)."""
    engine = make_engine(url)
    migrate(engine, url)
    return engine
