"""SQLite storage of PartGrasp: ``Store`` owns all SQL (see ``db.store``)."""

from db.faults import StoreDamaged
from db.rows import NotFound, VersionConflict
from db.store import DB_FILENAME, HOME_ENV, AlreadyExists, Store, default_home, open_store

__all__ = [
    "DB_FILENAME",
    "HOME_ENV",
    "AlreadyExists",
    "NotFound",
    "Store",
    "StoreDamaged",
    "VersionConflict",
    "default_home",
    "open_store",
]
