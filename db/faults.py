"""What went wrong with the SQLite file: one classification for every edge (REST, CLI, health).

SQLite reports damage, a full disk, a read-only file and lock waits all as
``sqlite3.DatabaseError`` (or its subclass ``OperationalError``); the
extended result code (``sqlite_errorcode``, Python 3.11) tells them apart.
:func:`classify` maps an exception to a :class:`Fault` whose ``kind`` the
edges turn into a status:

=============  ===================================================  ==========
kind           cause                                                REST
=============  ===================================================  ==========
``damaged``    the file is corrupt or not a database (CORRUPT,      500
               NOTADB), or a stored BLOB no longer matches its hash
``full``       the disk (or ``PRAGMA max_page_count``) is full      503
``readonly``   the file or its folder cannot be written (READONLY,  503
               CANTOPEN, PERM)
``io``         the operating system failed a read or write (IOERR)  503
``busy``       another writer held the lock past the busy timeout   503
``other``      any other SQLite error                               500
=============  ===================================================  ==========

:func:`quick_check` runs ``PRAGMA quick_check`` on a file without creating
or migrating it (``partgrasp serve`` refuses a file that fails it);
:func:`probe` is the cheap look ``/health`` takes every time.
"""

from __future__ import annotations

import os
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

SQLITE_BUSY, SQLITE_LOCKED, SQLITE_READONLY = 5, 6, 8
SQLITE_IOERR, SQLITE_CORRUPT, SQLITE_FULL, SQLITE_CANTOPEN = 10, 11, 13, 14
SQLITE_PERM, SQLITE_NOTADB = 3, 26

_KINDS = {
    SQLITE_CORRUPT: "damaged", SQLITE_NOTADB: "damaged", SQLITE_FULL: "full",
    SQLITE_READONLY: "readonly", SQLITE_CANTOPEN: "readonly", SQLITE_PERM: "readonly",
    SQLITE_IOERR: "io", SQLITE_BUSY: "busy", SQLITE_LOCKED: "busy",
}

WRITE_FAULTS = ("full", "readonly", "io")
"""Kinds that mean the store cannot be written at the moment (a retry may succeed later)."""


class StoreDamaged(RuntimeError):
    """The store's file is damaged: SQLite found corruption, or data no longer matches its hash.

    Raised by ``Store`` when it opens a file that is not a readable database
    and when a mesh BLOB read back does not match its sha256 key.
    """


@dataclass(frozen=True)
class Fault:
    """A classified storage error: ``kind`` (module table) and a one-line ``message``."""

    kind: str
    message: str


def classify(exc: BaseException) -> Fault | None:
    """The :class:`Fault` of a storage error, or None if ``exc`` is not one."""
    if isinstance(exc, StoreDamaged):
        return Fault("damaged", str(exc))
    if not isinstance(exc, sqlite3.Error):
        return None
    code = getattr(exc, "sqlite_errorcode", None)
    kind = _KINDS.get(code & 0xFF if isinstance(code, int) else -1)
    if kind is None:  # no code (e.g. an error raised by the sqlite3 module itself)
        text = str(exc).lower()
        kind = next((k for words, k in (("malformed", "damaged"), ("not a database", "damaged"),
                                        ("disk is full", "full"), ("readonly", "readonly"),
                                        ("locked", "busy")) if words in text), "other")
    return Fault(kind, str(exc))


def quick_check(path: str | Path, *, max_errors: int = 10) -> list[str]:
    """``PRAGMA quick_check`` of the SQLite file ``path``: its problems (empty list = sound).

    Opens the file read-only (nothing is created, migrated or written); a file
    that is not a database, or cannot be opened, is one problem. A missing
    file has none (it will be created).
    """
    p = Path(path)
    if not p.exists():
        return []
    try:
        conn = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error as exc:
        return [f"cannot open: {exc}"]
    try:
        rows = conn.execute(f"PRAGMA quick_check({int(max_errors)})").fetchall()
    except sqlite3.Error as exc:
        return [str(exc)]
    finally:
        conn.close()
    return [line for r in rows if r[0] != "ok" for line in check_lines(str(r[0]))]


def check_lines(message: str) -> list[str]:
    """The findings in one row of ``PRAGMA quick_check`` / ``integrity_check`` output.

    SQLite may pack several findings into one row, one per line, under a
    ``*** in database main ***`` heading; each finding becomes one line here.
    """
    return [ln.strip() for ln in message.splitlines()
            if ln.strip() and not ln.strip().startswith("***")]


@dataclass(frozen=True)
class Probe:
    """What :func:`probe` saw: the faults found (empty = healthy), the schema version read
    (None if unreadable) and whether the write lock was free (``"ok"``) or held by another
    writer past the timeout (``"busy"``, not a fault)."""

    faults: list[Fault] = field(default_factory=list)
    schema_version: int | None = None
    write_lock: str = "ok"


def probe(path: str | Path, *, min_free_bytes: int = 0, busy_timeout_s: float = 0.5) -> Probe:
    """Whether the SQLite file ``path`` can be read and written, cheaply (about a millisecond).

    Read: the header (``user_version``), the schema, and the root and first
    leaf page of every table (``NOT INDEXED``, so a table's own b-tree is read,
    not a covering index). Write: ``BEGIN IMMEDIATE`` then ``ROLLBACK`` takes
    and gives back the write lock (fails on a read-only file) without writing.
    Space: the free bytes of the file's file system against ``min_free_bytes``.
    Damage deeper in a table is not read here; ``PRAGMA quick_check`` (at
    ``serve``) and ``partgrasp db check`` read everything.
    """
    p = Path(path)
    if not p.is_file():
        return Probe([Fault("damaged", f"the database file {p} is missing")])
    found: list[Fault] = []
    version, lock = None, "ok"
    try:
        conn = sqlite3.connect(f"{p.resolve().as_uri()}?mode=rw", uri=True,
                               timeout=busy_timeout_s, isolation_level=None)
    except sqlite3.Error as exc:
        return Probe([classify(exc) or Fault("other", str(exc))])
    try:
        version = int(conn.execute("PRAGMA user_version").fetchone()[0])
        tables = [r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'")]
        for table in tables:
            conn.execute(f'SELECT 1 FROM "{table}" NOT INDEXED LIMIT 1').fetchall()
        try:
            conn.execute("BEGIN IMMEDIATE")
            conn.execute("ROLLBACK")
        except sqlite3.OperationalError as exc:
            fault = classify(exc)
            if fault is None or fault.kind != "busy":
                raise
            lock = "busy"
    except sqlite3.Error as exc:
        found.append(classify(exc) or Fault("other", str(exc)))
    finally:
        conn.close()
    try:
        st = os.statvfs(p.parent)
        free = st.f_bavail * st.f_frsize
        if free < min_free_bytes:
            found.append(Fault("full", f"only {free} bytes free on the data folder's disk "
                                       f"(less than {min_free_bytes}, PARTGRASP_MIN_FREE_BYTES)"))
    except OSError as exc:
        found.append(Fault("io", f"cannot stat the data folder: {exc}"))
    return Probe(found, version, lock)
