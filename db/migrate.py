"""Schema migrations: ordered SQL files applied at start, tracked by ``PRAGMA user_version``.

Migration ``n`` is the file ``db/migrations/NNNN_<what>.sql`` with ``NNNN == n``
(numbering starts at 1 and has no gaps). ``user_version`` holds the number of
the last migration applied, so an empty file is at version 0.

Each migration runs in its own ``BEGIN IMMEDIATE`` transaction together with
the ``user_version`` bump, and the current version is re-read after the write
lock is taken: two processes opening the same fresh database at once apply
every migration exactly once, and a migration that fails half way leaves the
database at the previous version.

Migrations that rebuild a table (SQLite's ``ALTER TABLE`` is limited) would
need ``PRAGMA foreign_keys=OFF`` around them, which cannot be changed inside a
transaction; none does so far. Add such a step here when one is needed.
"""

from __future__ import annotations

import logging
import re
import sqlite3
from dataclasses import dataclass
from importlib import resources

logger = logging.getLogger(__name__)

_FILE_RE = re.compile(r"^(\d{4})_([a-z0-9_]+)\.sql$")


class SchemaTooNew(RuntimeError):
    """The database was written by a newer PartGrasp (its version is above ours)."""


@dataclass(frozen=True)
class Migration:
    """One schema step: ``version`` (1-based), its file ``name`` and SQL text."""

    version: int
    name: str
    sql: str


def migrations() -> tuple[Migration, ...]:
    """Return the migrations shipped in ``db/migrations``, ordered by version.

    Raises ``RuntimeError`` if the numbering has a gap or a duplicate, which
    would make ``user_version`` ambiguous.
    """
    found = []
    for entry in resources.files("db").joinpath("migrations").iterdir():
        m = _FILE_RE.match(entry.name)
        if m:
            found.append(Migration(int(m.group(1)), entry.name, entry.read_text("utf-8")))
    found.sort(key=lambda mig: mig.version)
    versions = [mig.version for mig in found]
    if versions != list(range(1, len(found) + 1)):
        raise RuntimeError(f"migration files must be numbered 1..n without gaps, got {versions}")
    return tuple(found)


def latest_version() -> int:
    """Number of shipped migrations, i.e. the schema version after a full migration."""
    return len(migrations())


def split_statements(sql: str) -> list[str]:
    """Split an SQL script into complete statements.

    Uses SQLite's own tokenizer (``sqlite3.complete_statement``) so the
    semicolons inside ``CREATE TRIGGER ... BEGIN ...; END;`` and inside string
    literals do not end a statement. ``Connection.executescript`` cannot be
    used because it commits any open transaction first.
    """
    statements: list[str] = []
    buf = ""
    for piece in sql.split(";"):
        buf += piece + ";"
        if sqlite3.complete_statement(buf):
            stmt = _strip_comments(buf).strip()
            if stmt != ";":
                statements.append(stmt)
            buf = ""
    if _strip_comments(buf[:-1]).strip():
        raise ValueError(f"incomplete SQL statement at end of script: {buf[:-1].strip()[:80]!r}")
    return statements


def _strip_comments(sql: str) -> str:
    """Drop whole-line ``--`` comments (keeps error messages short)."""
    return "\n".join(line for line in sql.splitlines() if not line.lstrip().startswith("--"))


def user_version(conn: sqlite3.Connection) -> int:
    """Read ``PRAGMA user_version`` of ``conn``."""
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def migrate(conn: sqlite3.Connection, target: int | None = None) -> int:
    """Apply the pending migrations up to ``target`` (default: all) and return the new version.

    ``conn`` must be in autocommit mode (``isolation_level=None``) and not in a
    transaction. Idempotent: a database already at ``target`` is left alone.
    Raises ``SchemaTooNew`` if the database is ahead of the shipped migrations.
    """
    if conn.in_transaction:
        raise RuntimeError("migrate() needs a connection outside a transaction")
    steps = migrations()
    target = len(steps) if target is None else target
    if not 0 <= target <= len(steps):
        raise ValueError(f"target version {target} outside 0..{len(steps)}")
    current = user_version(conn)
    if current > len(steps):
        raise SchemaTooNew(
            f"database schema version {current} is newer than this code ({len(steps)})"
        )
    for step in steps[current:target]:
        conn.execute("BEGIN IMMEDIATE")
        try:
            # Another process may have migrated while we waited for the lock.
            if user_version(conn) >= step.version:
                conn.execute("COMMIT")
                continue
            for stmt in split_statements(step.sql):
                conn.execute(stmt)
            conn.execute(f"PRAGMA user_version = {step.version:d}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        logger.info("applied schema migration %s", step.name)
    return user_version(conn)
