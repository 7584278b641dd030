"""The PartGrasp SQLite store: every table of the pipeline behind one ``Store`` class.

Where the data lives
    ``open_store()`` opens ``partgrasp.sqlite`` inside the data folder
    ``$PARTGRASP_HOME`` (default ``~/.local/share/partgrasp``), creating the
    folder on first use. ``Store(path)`` opens any file (tests use ``tmp_path``).

How it is stored
    Python's ``sqlite3`` in autocommit mode with explicit transactions; WAL
    journal (readers never block the writer, so the REST server, the labelling
    UI and a CLI worker can share the file), ``foreign_keys=ON``,
    ``synchronous=NORMAL``, a busy timeout for concurrent writers. The schema is
    versioned with ``PRAGMA user_version`` and migrated at open (``db.migrate``,
    SQL files in ``db/migrations``).

    Every public write runs in one ``BEGIN IMMEDIATE`` transaction (batch writes
    such as ``add_objects`` included), so a failure half way stores nothing.
    ``Store.transaction()`` groups several calls into one; nested use becomes a
    savepoint.

    Meshes are stored once per content in a ``meshes`` table: the BLOB is the
    binary PLY of ``planner.mesh_io.mesh_to_ply_bytes`` (float64 vertices, faces
    in order, so face ``i`` of the segmentation BLOBs is face ``i`` of the
    mesh) keyed by the sha256 of those bytes. PLY rather than raw arrays because
    the BLOB is then a file any mesh tool opens (``sqlite3 ... "select data"`` >
    x.ply) and the REST API can serve it as is; content-keyed so identical
    meshes (re-imports, copies) share one row and ``check()`` can verify them.
    Other arrays are little-endian BLOBs encoded in ``db.codec``; JSON columns
    hold parameters, tasks and results.

    Rows a tutor edits carry a ``version``: the parts (labels) of a
    segmentation (``segmentations.version``) and an object's choice of current
    segmentation (``objects.version``). Updates take the expected version and
    compare it in the UPDATE's WHERE clause, so of two tutors who read version 1
    exactly one succeeds and the other gets ``VersionConflict``.

Callers see numpy arrays and frozen row dataclasses (``db.rows``), never SQL
or BLOBs.
"""

from __future__ import annotations

import dataclasses
import logging
import numbers
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from db import codec, faults, migrate
from db.rows import (
    API_ROLES,
    JOB_STATUSES,
    OBJECT_SOURCES,
    OBJECT_STATUSES,
    ApiKeyRow,
    CategoryRow,
    EvaluationRow,
    GraspRow,
    HandRow,
    JobRow,
    NotFound,
    ObjectRow,
    PartRow,
    SegmentationRow,
    TemplateRow,
    VersionConflict,
    WeightsRow,
)
from planner.categories import CATEGORIES as BUILTIN_CATEGORIES
from planner.categories import FUNCTIONAL_LABELS, Category, PartSpec

logger = logging.getLogger(__name__)

HOME_ENV = "PARTGRASP_HOME"
DEFAULT_HOME = "~/.local/share/partgrasp"
DB_FILENAME = "partgrasp.sqlite"
BUSY_TIMEOUT_S = 10.0


class AlreadyExists(ValueError):
    """A row with this unique key (object name, hand name, key hash) exists."""


def default_home() -> Path:
    """The data folder: ``$PARTGRASP_HOME`` if set, else ``~/.local/share/partgrasp``.

    Only computes the path; ``open_store`` creates the folder.
    """
    return Path(os.environ.get(HOME_ENV) or DEFAULT_HOME).expanduser()


def open_store(home: str | Path | None = None) -> Store:
    """Open (creating folder and database if needed) ``<home>/partgrasp.sqlite``.

    ``home`` defaults to ``default_home()``.
    """
    folder = Path(home).expanduser() if home is not None else default_home()
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)  # the mode applies if it is new
    return Store(folder / DB_FILENAME)


_REQUIRED_PARTS = " UNION ALL ".join(
    f"SELECT '{c.name}', '{p}', {i}" for c in BUILTIN_CATEGORIES.values()
    for i, p in enumerate(c.part_names)
)
"""The built-in categories' parts: every one must be named on a complete instance."""

_OBJECT_SELECT = f"""
WITH required(category, name, position) AS ({_REQUIRED_PARTS})
SELECT o.*, CASE
    WHEN o.current_segmentation_id IS NULL THEN '{OBJECT_STATUSES[0]}'
    WHEN NOT EXISTS (SELECT 1 FROM parts p WHERE p.segmentation_id = o.current_segmentation_id)
        THEN '{OBJECT_STATUSES[1]}'
    WHEN o.missing_parts IS NOT NULL THEN '{OBJECT_STATUSES[4]}'
    WHEN EXISTS (
        SELECT 1 FROM templates t JOIN segmentations s ON s.id = o.current_segmentation_id
        WHERE t.category = o.category AND t.created_at >= s.updated_at)
        THEN '{OBJECT_STATUSES[3]}'
    ELSE '{OBJECT_STATUSES[2]}'
END AS status
FROM (
    SELECT o.*, (
        SELECT json_group_array(r.name) FROM (
            SELECT name FROM required r WHERE r.category = o.category AND NOT EXISTS (
                SELECT 1 FROM parts p
                WHERE p.segmentation_id = o.current_segmentation_id AND p.name = r.name)
            ORDER BY position) r
        HAVING count(*) > 0
    ) AS missing_parts
    FROM objects o
) o
"""

_PART_KEYS = frozenset(
    {"name", "segment_ids", "segment", "functional_label", "grasp_prohibited", "tasks"}
)
_PART_ROW_KEYS = frozenset({"id", "segmentation_id", "object_id"})
_JOB_FIELDS = frozenset({"status", "progress_done", "progress_total", "error", "result", "worker"})


class Store:
    """One SQLite database of PartGrasp; see the module docstring for the storage rules.

    A ``Store`` may be shared between threads (calls are serialised by a lock);
    separate processes open their own ``Store`` on the same file.
    ``clock`` returns the current time in seconds since the epoch (injectable
    for tests).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        busy_timeout_s: float = BUSY_TIMEOUT_S,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.path = Path(path)
        self._clock = clock
        self._lock = threading.RLock()
        self._savepoints = 0
        _create_private(self.path)
        self._conn = sqlite3.connect(
            str(self.path), isolation_level=None, check_same_thread=False, timeout=busy_timeout_s
        )
        try:
            self._conn.row_factory = sqlite3.Row
            self._conn.execute("PRAGMA foreign_keys = ON")
            mode = self._set_wal(busy_timeout_s)
            if mode != "wal":
                logger.warning("journal_mode is %s, not WAL, for %s", mode, self.path)
            self._conn.execute("PRAGMA synchronous = NORMAL")
            migrate.migrate(self._conn)
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            fault = faults.classify(exc)
            if fault is not None and fault.kind == "damaged":
                raise faults.StoreDamaged(
                    f"{self.path} cannot be read: {exc} (not a PartGrasp database, or "
                    "damaged)") from None
            raise
        except BaseException:
            self._conn.close()
            raise

    def _set_wal(self, timeout_s: float) -> str:
        """Switch to WAL (persistent in the file) and return the journal mode.

        The switch needs a moment of exclusive access, and SQLite reports
        "database is locked" at once instead of waiting when several processes
        open a fresh file together, so retry for up to ``timeout_s``.
        """
        mode = str(self._conn.execute("PRAGMA journal_mode").fetchone()[0]).lower()
        deadline = time.monotonic() + timeout_s
        while mode != "wal":
            try:
                mode = str(self._conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]).lower()
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.01)
                continue
            if mode != "wal":  # e.g. ":memory:" databases cannot use WAL
                break
        return mode

    # ------------------------------------------------------------------ basics

    def close(self) -> None:
        """Close the connection (idempotent)."""
        with self._lock:
            self._conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        """``PRAGMA user_version``: number of migrations applied."""
        with self._lock:
            return migrate.user_version(self._conn)

    def data_version(self) -> tuple[int, int]:
        """A value that changes whenever the stored data may have changed; compare with ``==``.

        ``(rows this store changed, PRAGMA data_version)``: the first is the
        connection's ``total_changes`` (this store's own writes, from any
        thread), the second changes when another connection commits (another
        ``Store`` on the file, another process). Reads no table (microseconds),
        so a cache of answers computed from the data can check it per request.
        """
        with self._lock:
            pragma = self._conn.execute("PRAGMA data_version").fetchone()[0]
            return int(self._conn.total_changes), int(pragma)

    @property
    def journal_mode(self) -> str:
        """SQLite journal mode of the open database (``"wal"``)."""
        with self._lock:
            return str(self._conn.execute("PRAGMA journal_mode").fetchone()[0]).lower()

    @contextmanager
    def transaction(self) -> Iterator[Store]:
        """Group writes: ``BEGIN IMMEDIATE`` ... ``COMMIT``, ``ROLLBACK`` on any exception.

        Inside an open transaction this is a savepoint, so public methods
        (each a transaction of its own) compose: everything in the outer
        ``with`` block is stored, or nothing.
        """
        with self._lock:
            if self._conn.in_transaction:
                self._savepoints += 1
                name = f"sp{self._savepoints}"
                self._conn.execute(f"SAVEPOINT {name}")
                try:
                    yield self
                except BaseException:
                    if self._conn.in_transaction:  # see below: SQLite may have rolled back
                        self._conn.execute(f"ROLLBACK TO {name}")
                        self._conn.execute(f"RELEASE {name}")
                    raise
                else:
                    self._conn.execute(f"RELEASE {name}")
                finally:
                    self._savepoints -= 1
            else:
                self._conn.execute("BEGIN IMMEDIATE")
                try:
                    yield self
                except BaseException:
                    # After SQLITE_FULL, IOERR, NOMEM or BUSY SQLite may already have rolled
                    # the whole transaction back; a second ROLLBACK would raise and hide why.
                    if self._conn.in_transaction:
                        self._conn.execute("ROLLBACK")
                    raise
                else:
                    try:
                        self._conn.execute("COMMIT")
                    except BaseException:  # e.g. the disk filled while the WAL was written
                        if self._conn.in_transaction:  # never leave it open for later calls
                            self._conn.execute("ROLLBACK")
                        raise

    def _all(self, sql: str, params: Sequence[Any] = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self._conn.execute(sql, params).fetchall()

    def _one(self, sql: str, params: Sequence[Any] = ()) -> sqlite3.Row | None:
        with self._lock:
            return self._conn.execute(sql, params).fetchone()

    def _exec(self, sql: str, params: Sequence[Any] = ()) -> sqlite3.Cursor:
        """Run a write; callers hold a transaction."""
        return self._conn.execute(sql, params)

    def _now(self) -> float:
        return float(self._clock())

    # -------------------------------------------------------------- categories

    def ensure_categories(self, categories: Iterable[Category]) -> None:
        """Insert or update categories and their part vocabularies (one transaction).

        A vocabulary part that is no longer listed is deleted; if templates
        still refer to it the foreign key fails and nothing changes.
        """
        with self.transaction():
            for c in categories:
                lo, hi = (float(x) for x in c.length_m)
                self._exec(
                    "INSERT INTO categories(name, description, default_count, length_min_m,"
                    " length_max_m) VALUES (?, ?, ?, ?, ?) ON CONFLICT(name) DO UPDATE SET"
                    " description=excluded.description, default_count=excluded.default_count,"
                    " length_min_m=excluded.length_min_m, length_max_m=excluded.length_max_m",
                    (c.name, c.description, int(c.default_count), lo, hi),
                )
                names = [p.name for p in c.parts]
                if len(set(names)) != len(names):
                    raise ValueError(f"category {c.name!r} lists a part twice: {names}")
                marks = ",".join("?" * len(names))
                self._exec(
                    f"DELETE FROM category_parts WHERE category = ? AND name NOT IN ({marks})",
                    (c.name, *names),
                )
                for pos, p in enumerate(c.parts):
                    label = _check_label(p.functional_label)
                    self._exec(
                        "INSERT INTO category_parts(category, name, position, functional_label,"
                        " grasp_prohibited, tasks) VALUES (?, ?, ?, ?, ?, ?)"
                        " ON CONFLICT(category, name) DO UPDATE SET position=excluded.position,"
                        " functional_label=excluded.functional_label,"
                        " grasp_prohibited=excluded.grasp_prohibited, tasks=excluded.tasks",
                        (c.name, p.name, pos, label, int(bool(p.grasp_prohibited)),
                         codec.to_json(_check_tasks(p.tasks))),
                    )

    def list_categories(self) -> list[CategoryRow]:
        """All stored categories, by name."""
        with self._lock:
            names = [r["name"] for r in self._all("SELECT name FROM categories ORDER BY name")]
            return [self.get_category(n) for n in names]

    def get_category(self, name: str) -> CategoryRow:
        """The category ``name`` with its vocabulary; ``NotFound`` if not stored."""
        with self._lock:
            r = self._one("SELECT * FROM categories WHERE name = ?", (name,))
            if r is None:
                raise NotFound(f"category {name!r} is not stored (call ensure_categories)")
            parts = self._all(
                "SELECT * FROM category_parts WHERE category = ? ORDER BY position", (name,)
            )
        return CategoryRow(
            name=r["name"],
            description=r["description"],
            default_count=r["default_count"],
            length_m=(r["length_min_m"], r["length_max_m"]),
            parts=tuple(
                PartSpec(
                    p["name"], p["functional_label"], bool(p["grasp_prohibited"]),
                    tuple(codec.from_json(p["tasks"])),
                )
                for p in parts
            ),
        )

    def part_name_uses(self, category: str, name: str) -> dict[str, int]:
        """What refers to part ``name`` of ``category``: counts of ``parts`` (labelled parts
        of any segmentation, current or kept for undo), ``grasps``, ``templates`` and
        ``ground_truth`` (objects whose generated ground truth names it); only non-zero counts.
        """
        with self._lock:
            r = self._one(
                "SELECT"
                " (SELECT COUNT(*) FROM parts p JOIN objects o ON o.id = p.object_id"
                "  WHERE o.category = ?1 AND p.name = ?2) AS parts,"
                " (SELECT COUNT(*) FROM grasps g JOIN objects o ON o.id = g.object_id"
                "  WHERE o.category = ?1 AND g.part_name = ?2) AS grasps,"
                " (SELECT COUNT(*) FROM templates t WHERE t.category = ?1 AND t.part_name = ?2)"
                "  AS templates,"
                " (SELECT COUNT(*) FROM objects o WHERE o.category = ?1"
                "  AND o.gt_part_names IS NOT NULL AND EXISTS (SELECT 1 FROM"
                "  json_each(o.gt_part_names) j WHERE j.value = ?2)) AS ground_truth",
                (category, name),
            )
        return {k: int(r[k]) for k in r.keys() if r[k]}

    def remove_category_part(self, category: str, name: str) -> dict[str, int]:
        """Delete part ``name`` from the vocabulary of ``category`` if nothing refers to it.

        Returns :meth:`part_name_uses` as checked inside the same transaction:
        empty means the name was removed, otherwise nothing changed.
        ``NotFound`` if the category or the part name is not stored.
        """
        with self.transaction():
            if name not in self.get_category(category).part_names:
                raise NotFound(f"{category!r} has no part name {name!r}")
            uses = self.part_name_uses(category, name)
            if not uses:
                self._exec("DELETE FROM category_parts WHERE category = ? AND name = ?",
                           (category, name))
            return uses

    # ----------------------------------------------------------------- objects

    def add_object(
        self,
        *,
        name: str,
        category: str,
        vertices: np.ndarray,
        faces: np.ndarray,
        source: str,
        gt_face_part: np.ndarray | None = None,
        gt_part_names: Sequence[str] | None = None,
        params: Mapping[str, Any] | None = None,
    ) -> int:
        """Store one object and its mesh; return its id.

        vertices : (n, 3) float, metres, canonical category frame
        faces : (m, 3) int vertex indices, m >= 1
        source : ``"generated"`` or ``"imported"``
        gt_face_part : (m,) int, ground-truth part per face as an index into
            ``gt_part_names`` (default: the category's vocabulary order), -1 = none
        params : JSON-able generator parameters / import provenance

        Raises ``AlreadyExists`` for a taken name, ``NotFound`` for an unknown
        category, ``ValueError`` for malformed arrays.
        """
        with self.transaction():
            return self._insert_object(
                name=name, category=category, vertices=vertices, faces=faces, source=source,
                gt_face_part=gt_face_part, gt_part_names=gt_part_names, params=params,
            )

    def add_objects(self, items: Iterable[Mapping[str, Any]]) -> list[int]:
        """Store many objects (keyword dicts of ``add_object``) in ONE transaction.

        If any item is invalid, none is stored.
        """
        with self.transaction():
            return [self._insert_object(**dict(item)) for item in items]

    def _insert_object(
        self,
        *,
        name: str,
        category: str,
        vertices: np.ndarray,
        faces: np.ndarray,
        source: str,
        gt_face_part: np.ndarray | None = None,
        gt_part_names: Sequence[str] | None = None,
        params: Mapping[str, Any] | None = None,
    ) -> int:
        from planner.mesh_io import mesh_to_ply_bytes

        if not isinstance(name, str) or not name:
            raise ValueError("object name must be a non-empty string")
        if source not in OBJECT_SOURCES:
            raise ValueError(f"source must be one of {OBJECT_SOURCES}, got {source!r}")
        cat = self.get_category(category)
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        if not np.isfinite(v).all():
            raise ValueError("vertices must be finite")
        data = mesh_to_ply_bytes(v, f)
        if len(f) == 0:
            raise ValueError("an object needs at least one face")
        gt_blob, gt_names_json = None, None
        if gt_face_part is not None:
            names = tuple(cat.part_names if gt_part_names is None else gt_part_names)
            unknown = [n for n in names if n not in cat.part_names]
            if unknown or len(set(names)) != len(names):
                raise ValueError(
                    f"gt_part_names {names} must be distinct parts of {category!r} "
                    f"{cat.part_names}"
                )
            gt = np.asarray(gt_face_part)
            if gt.shape != (len(f),):
                raise ValueError(f"gt_face_part must have shape ({len(f)},), got {gt.shape}")
            if gt.size and (gt.min() < -1 or gt.max() >= len(names)):
                raise ValueError(f"gt_face_part values must lie in [-1, {len(names)})")
            gt_blob, gt_names_json = codec.int32_to_blob(gt), codec.to_json(list(names))
        elif gt_part_names is not None:
            raise ValueError("gt_part_names given without gt_face_part")
        if self._one("SELECT 1 FROM objects WHERE name = ?", (name,)) is not None:
            raise AlreadyExists(f"an object named {name!r} exists")
        sha = codec.sha256_hex(data)
        self._exec(
            "INSERT OR IGNORE INTO meshes(sha256, data, n_vertices, n_faces) VALUES (?, ?, ?, ?)",
            (sha, data, len(v), len(f)),
        )
        ext = v.max(axis=0) - v.min(axis=0)
        cur = self._exec(
            "INSERT INTO objects(name, category, source, mesh_sha256, n_vertices, n_faces,"
            " extent_x, extent_y, extent_z, params, gt_face_part, gt_part_names, created_at)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (name, category, source, sha, len(v), len(f), *map(float, ext),
             codec.to_json(codec.as_mapping(params)), gt_blob, gt_names_json, self._now()),
        )
        return int(cur.lastrowid)

    def get_object(self, object_id: int) -> ObjectRow:
        """The object ``object_id``; ``NotFound`` if absent."""
        r = self._one(_OBJECT_SELECT + " WHERE o.id = ?", (int(object_id),))
        if r is None:
            raise NotFound(f"no object with id {object_id}")
        return _object_row(r)

    def find_object(self, name: str) -> ObjectRow:
        """The object called ``name``; ``NotFound`` if absent."""
        r = self._one(_OBJECT_SELECT + " WHERE o.name = ?", (name,))
        if r is None:
            raise NotFound(f"no object named {name!r}")
        return _object_row(r)

    def list_objects(
        self, category: str | None = None, *, status: str | None = None
    ) -> list[ObjectRow]:
        """Objects by id, optionally of one ``category`` and/or one ``status``."""
        where, args = [], []
        if category is not None:
            where.append("o.category = ?")
            args.append(category)
        sql = _OBJECT_SELECT + (" WHERE " + " AND ".join(where) if where else "")
        rows = [_object_row(r) for r in self._all(sql + " ORDER BY o.id", args)]
        if status is not None:
            if status not in OBJECT_STATUSES:
                raise ValueError(f"status must be one of {OBJECT_STATUSES}, got {status!r}")
            rows = [r for r in rows if r.status == status]
        return rows

    def object_mesh(self, object_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The object's mesh exactly as stored.

        Returns ``(vertices (n, 3) float64 metres, faces (m, 3) int64)``.
        """
        return _decode_mesh(self.object_mesh_bytes(object_id))

    def object_mesh_bytes(self, object_id: int) -> bytes:
        """The stored binary PLY of the object's mesh (e.g. to serve it as a file)."""
        r = self._one(
            "SELECT m.data, o.mesh_sha256 FROM objects o JOIN meshes m"
            " ON m.sha256 = o.mesh_sha256"
            " WHERE o.id = ?", (int(object_id),),
        )
        if r is None:
            raise NotFound(f"no object with id {object_id}")
        data = bytes(r["data"])
        # ~1 ms per MB: cheap beside decoding, and damaged geometry is never handed out
        if codec.sha256_hex(data) != r["mesh_sha256"]:
            raise faults.StoreDamaged(
                f"the stored mesh of object {object_id} does not match its sha256 "
                f"{r['mesh_sha256'][:12]}")
        return data

    def delete_object(self, object_id: int) -> None:
        """Delete an object with its segmentations, parts and grasps.

        Templates planned from its grasps stay (their ``source_grasp_id``
        becomes ``None``); its mesh is deleted unless another object shares it.
        """
        with self.transaction():
            obj = self.get_object(object_id)
            self._exec("DELETE FROM objects WHERE id = ?", (obj.id,))
            self._exec(
                "DELETE FROM meshes WHERE sha256 = ? AND NOT EXISTS"
                " (SELECT 1 FROM objects WHERE mesh_sha256 = ?)",
                (obj.mesh_sha256, obj.mesh_sha256),
            )

    # ----------------------------------------------------------- segmentations

    def add_segmentation(
        self,
        object_id: int,
        *,
        segment: np.ndarray,
        sdf: np.ndarray | None,
        params: Any,
        mode: str,
        parts: Iterable[Mapping[str, Any] | PartRow] | None = None,
        make_current: bool = True,
    ) -> int:
        """Store a segmentation of an object (and optionally its parts); return its id.

        segment : (n_faces,) int >= 0, segment id per face of the object's mesh
        sdf : (n_faces,) float, finite shape diameter per face in metres, or None
        params : JSON-able parameters of the algorithm, a mapping or a dataclass
            (e.g. ``planner.segmentation.SegmentationParams``) or None
        mode : name of the algorithm / mode (e.g. ``"sdf_gmm_gc"``, ``"ground_truth"``)
        parts : see ``update_parts``; make_current : make it the object's
            current segmentation (bumps the object's ``version``)
        """
        if not isinstance(mode, str) or not mode:
            raise ValueError("mode must be a non-empty string")
        with self.transaction():
            obj = self.get_object(object_id)
            seg = np.asarray(segment)
            if seg.shape != (obj.n_faces,):
                raise ValueError(
                    f"segment must have one id per face, shape ({obj.n_faces},), got {seg.shape}"
                )
            if seg.size and not np.issubdtype(seg.dtype, np.integer):
                raise ValueError(f"segment ids must be integers, got {seg.dtype}")
            if seg.size and seg.min() < 0:
                raise ValueError("segment ids must be >= 0")
            n_segments = int(seg.max()) + 1 if seg.size else 0
            sdf_blob = None
            if sdf is not None:
                s = np.asarray(sdf, dtype=np.float64)
                if s.shape != (obj.n_faces,):
                    raise ValueError(f"sdf must have shape ({obj.n_faces},), got {s.shape}")
                if not np.isfinite(s).all():
                    raise ValueError("sdf must be finite")
                sdf_blob = codec.float64_to_blob(s)
            now = self._now()
            # The labels' version continues above every version of the object's other
            # segmentations, so a version read from one of them never matches this one.
            cur = self._exec(
                "INSERT INTO segmentations(object_id, mode, params, n_faces, n_segments,"
                " face_segment, face_sdf, version, created_at, updated_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, (SELECT COALESCE(MAX(version), 0) + 1"
                " FROM segmentations WHERE object_id = ?), ?, ?)",
                (obj.id, mode, codec.to_json(codec.as_mapping(params)), obj.n_faces, n_segments,
                 codec.int32_to_blob(seg), sdf_blob, obj.id, now, now),
            )
            seg_id = int(cur.lastrowid)
            if parts is not None:
                self._insert_parts(seg_id, obj.id, obj.category, n_segments, parts)
            if make_current:
                self._exec(
                    "UPDATE objects SET current_segmentation_id = ?, version = version + 1"
                    " WHERE id = ?", (seg_id, obj.id),
                )
            return seg_id

    def get_segmentation(self, segmentation_id: int) -> SegmentationRow:
        """The segmentation ``segmentation_id``; ``NotFound`` if absent."""
        r = self._one("SELECT * FROM segmentations WHERE id = ?", (int(segmentation_id),))
        if r is None:
            raise NotFound(f"no segmentation with id {segmentation_id}")
        return _segmentation_row(r)

    def list_segmentations(self, object_id: int) -> list[SegmentationRow]:
        """All segmentations of an object, oldest first."""
        rows = self._all(
            "SELECT * FROM segmentations WHERE object_id = ? ORDER BY id", (int(object_id),)
        )
        return [_segmentation_row(r) for r in rows]

    def current_segmentation(self, object_id: int) -> SegmentationRow | None:
        """The object's current segmentation, or None; ``NotFound`` for an unknown object."""
        with self._lock:
            obj = self.get_object(object_id)
            if obj.current_segmentation_id is None:
                return None
            return self.get_segmentation(obj.current_segmentation_id)

    def set_current_segmentation(
        self, object_id: int, segmentation_id: int | None, *, expected_version: int
    ) -> int:
        """Choose the object's current segmentation (None = none); return the new version.

        Raises ``VersionConflict`` if the object's version is not
        ``expected_version`` (nothing changes), ``ValueError`` if the
        segmentation belongs to another object.
        """
        with self.transaction():
            if segmentation_id is not None:
                seg = self.get_segmentation(segmentation_id)
                if seg.object_id != int(object_id):
                    raise ValueError(
                        f"segmentation {segmentation_id} belongs to object {seg.object_id}, "
                        f"not {object_id}"
                    )
            cur = self._exec(
                "UPDATE objects SET current_segmentation_id = ?, version = version + 1"
                " WHERE id = ? AND version = ?",
                (segmentation_id, int(object_id), int(expected_version)),
            )
            if cur.rowcount == 0:
                raise self._conflict("objects", "object", object_id, expected_version)
            return int(expected_version) + 1

    def _conflict(self, table: str, what: str, row_id: int, expected: int) -> Exception:
        """After an optimistic UPDATE matched no row: NotFound or VersionConflict."""
        r = self._one(f"SELECT version FROM {table} WHERE id = ?", (int(row_id),))
        if r is None:
            return NotFound(f"no {what} with id {row_id}")
        return VersionConflict(
            f"{what} {row_id} is at version {r['version']}, not {expected}: "
            "someone saved in between; reload and re-apply",
            current_version=int(r["version"]),
            current_segmentation_id=int(row_id) if table == "segmentations" else None,
        )

    # ------------------------------------------------------------------- parts

    def list_parts(self, segmentation_id: int) -> list[PartRow]:
        """The labelled parts of a segmentation, in the order they were saved."""
        rows = self._all(
            "SELECT * FROM parts WHERE segmentation_id = ? ORDER BY id", (int(segmentation_id),)
        )
        return [_part_row(r) for r in rows]

    def update_parts(
        self,
        segmentation_id: int,
        parts: Iterable[Mapping[str, Any] | PartRow],
        *,
        expected_version: int,
    ) -> int:
        """Replace the parts (labels) of a segmentation; return the new version.

        Each part is a mapping (or a ``PartRow``) with ``name`` (a part of the
        object's category), ``segment_ids`` (iterable of int) or ``segment``
        (one int), and optionally ``functional_label``, ``grasp_prohibited``
        and ``tasks`` (defaults: the category vocabulary's). A segment belongs
        to at most one part; segments of no part are unlabelled.

        The version check is part of the UPDATE's WHERE clause: if another
        tutor saved since ``expected_version`` was read, ``VersionConflict``
        (with the stored ``current_version``) is raised and nothing changes.
        The new version is one above every version of the object's
        segmentations (``expected_version + 1`` for its newest one), so a
        version stays unique to one segmentation of the object even when an
        older one is labelled again (the UI's undo).
        """
        with self.transaction():
            now = self._now()
            cur = self._exec(
                "UPDATE segmentations SET updated_at = ?, version = 1 + (SELECT MAX(s.version)"
                " FROM segmentations s WHERE s.object_id = segmentations.object_id)"
                " WHERE id = ? AND version = ?",
                (now, int(segmentation_id), int(expected_version)),
            )
            if cur.rowcount == 0:
                raise self._conflict("segmentations", "segmentation", segmentation_id,
                                     expected_version)
            seg = self._one(
                "SELECT s.object_id, s.n_segments, o.category FROM segmentations s"
                " JOIN objects o ON o.id = s.object_id WHERE s.id = ?", (int(segmentation_id),),
            )
            self._exec("DELETE FROM parts WHERE segmentation_id = ?", (int(segmentation_id),))
            self._insert_parts(
                int(segmentation_id), seg["object_id"], seg["category"], seg["n_segments"], parts
            )
            return self.get_segmentation(segmentation_id).version

    def update_current_parts(
        self,
        object_id: int,
        parts: Iterable[Mapping[str, Any] | PartRow],
        *,
        expected_version: int,
        segmentation_id: int | None = None,
    ) -> SegmentationRow:
        """Replace the labels of the object's current segmentation; return it as saved.

        ``segmentation_id`` is the segmentation the labels were read from: if
        the object was re-segmented since, ``VersionConflict`` names the
        current segmentation and its version, and nothing changes. Without it
        only the version is compared, which is enough for segmentations stored
        by this code (their versions continue above those of the object's
        earlier segmentations, see ``add_segmentation``). The current
        segmentation is read and updated in one transaction, so a concurrent
        re-segmentation cannot slip in between. ``NotFound`` for an unknown or
        unsegmented object; otherwise as ``update_parts``.
        """
        with self.transaction():
            obj = self.get_object(object_id)
            current = obj.current_segmentation_id
            if current is None:
                raise NotFound(f"object {obj.id} is not segmented yet")
            if segmentation_id is not None:
                self.require_current(obj.id, segmentation_id)
            self.update_parts(current, parts, expected_version=expected_version)
            return self.get_segmentation(current)

    def require_current(
        self, object_id: int, segmentation_id: int | None, *, expected_version: int | None = None
    ) -> ObjectRow:
        """The object, if its current segmentation is still the one an edit was read from.

        ``segmentation_id`` is the segmentation the editor holds (None: it saw
        the object unsegmented) and ``expected_version`` its labels' version
        then (None: not compared). Otherwise ``VersionConflict`` names the
        current segmentation and its labels' version (0 and None when the
        object has none). Call it inside the ``transaction()`` of the write it
        guards, so nothing can change between the check and the write: this is
        the rule of every label and segmentation save (``update_current_parts``,
        the UI's edits and undo).
        """
        with self.transaction():
            obj = self.get_object(object_id)
            current = obj.current_segmentation_id
            held = None if segmentation_id is None else int(segmentation_id)
            seg = None if current is None else self.get_segmentation(current)
            version = 0 if seg is None else seg.version
            if current != held:
                now = "it has none" if current is None else (
                    f"its current segmentation is {current} (labels version {version})")
                raise VersionConflict(
                    f"object {obj.id} was re-segmented: {now}, not {held}; reload and re-apply",
                    current_version=version, current_segmentation_id=current)
            if expected_version is not None and version != int(expected_version):
                raise VersionConflict(
                    f"segmentation {current} is at version {version}, not {expected_version}: "
                    "someone saved in between; reload and re-apply",
                    current_version=version, current_segmentation_id=current)
            return obj

    def _insert_parts(
        self,
        segmentation_id: int,
        object_id: int,
        category: str,
        n_segments: int,
        parts: Iterable[Mapping[str, Any] | PartRow],
    ) -> None:
        cat = self.get_category(category)
        seen_names: set[str] = set()
        used: dict[int, str] = {}
        rows = []
        for p in parts:
            d = dict(p) if isinstance(p, Mapping) else dataclasses.asdict(p)
            unknown = set(d) - _PART_KEYS - _PART_ROW_KEYS
            if unknown:
                raise ValueError(f"unknown part keys {sorted(unknown)}")
            name = d.get("name")
            if name not in cat.part_names:
                raise ValueError(f"{name!r} is not a part of {category!r} {cat.part_names}")
            if name in seen_names:
                raise ValueError(f"part {name!r} given twice; list all its segments in one part")
            seen_names.add(name)
            if "segment_ids" in d and "segment" in d:
                raise ValueError("give segment_ids or segment, not both")
            ids = [d["segment"]] if "segment" in d else list(d.get("segment_ids", ()))
            ids_arr = np.asarray(ids)
            if not ids or not np.issubdtype(ids_arr.dtype, np.integer):
                raise ValueError(f"part {name!r} needs at least one integer segment id")
            if ids_arr.min() < 0 or ids_arr.max() >= n_segments:
                raise ValueError(f"part {name!r}: segment ids must lie in [0, {n_segments})")
            for s in sorted({int(i) for i in ids_arr}):
                if s in used:
                    raise ValueError(f"segment {s} is in parts {used[s]!r} and {name!r}")
                used[s] = name
            spec = cat.part(name)
            label = _check_label(d.get("functional_label") or spec.functional_label)
            prohibited = d.get("grasp_prohibited")
            prohibited = spec.grasp_prohibited if prohibited is None else bool(prohibited)
            tasks = spec.tasks if d.get("tasks") is None else _check_tasks(d["tasks"])
            rows.append((
                segmentation_id, object_id, name, codec.to_json(sorted({int(i) for i in ids})),
                label, int(prohibited), codec.to_json(list(tasks)),
            ))
        self._conn.executemany(
            "INSERT INTO parts(segmentation_id, object_id, name, segment_ids, functional_label,"
            " grasp_prohibited, tasks) VALUES (?, ?, ?, ?, ?, ?, ?)",
            rows,
        )

    def face_parts(self, segmentation_id: int) -> tuple[np.ndarray, tuple[str, ...]]:
        """Per-face part labels of a segmentation, encoded like the ground truth.

        Returns ``(face_part (n_faces,) int32, names)``: ``face_part[i]`` indexes
        ``names`` (the category's vocabulary order), -1 = face in no part.
        """
        with self._lock:
            seg = self.get_segmentation(segmentation_id)
            cat = self.get_category(self.get_object(seg.object_id).category)
            lut = np.full(seg.n_segments, -1, dtype=np.int32)
            for p in self.list_parts(segmentation_id):
                lut[list(p.segment_ids)] = cat.part_names.index(p.name)
        return lut[seg.face_segment], cat.part_names

    # ------------------------------------------------------------------- hands

    def add_hand(
        self,
        name: str,
        *,
        urdf_path: str | Path,
        descriptor: Mapping[str, Any] | None = None,
        replace: bool = False,
    ) -> None:
        """Store a hand; ``replace=True`` overwrites an existing one, else ``AlreadyExists``."""
        if not isinstance(name, str) or not name:
            raise ValueError("hand name must be a non-empty string")
        with self.transaction():
            exists = self._one("SELECT 1 FROM hands WHERE name = ?", (name,)) is not None
            if exists and not replace:
                raise AlreadyExists(f"a hand named {name!r} exists")
            self._exec(
                "INSERT INTO hands(name, urdf_path, descriptor, created_at) VALUES (?, ?, ?, ?)"
                " ON CONFLICT(name) DO UPDATE SET urdf_path=excluded.urdf_path,"
                " descriptor=excluded.descriptor",
                (name, str(urdf_path), codec.to_json(codec.as_mapping(descriptor)), self._now()),
            )

    def list_hands(self) -> list[HandRow]:
        """All hands, by name."""
        return [_hand_row(r) for r in self._all("SELECT * FROM hands ORDER BY name")]

    def get_hand(self, name: str) -> HandRow:
        """The hand ``name``; ``NotFound`` if absent."""
        r = self._one("SELECT * FROM hands WHERE name = ?", (name,))
        if r is None:
            raise NotFound(f"no hand named {name!r}")
        return _hand_row(r)

    # ------------------------------------------------------------------ grasps

    def add_grasps(self, rows: Iterable[Mapping[str, Any]]) -> list[int]:
        """Store grasps (one transaction); return their ids in order.

        Each row: ``object_id``, ``part_name`` (a part of the object's
        category), ``hand``, ``T_part_tcp`` (4, 4) rigid, ``joints`` (j,) float,
        ``contact_points`` and ``contact_normals`` (k, 3) float in the part
        frame, ``epsilon`` >= 0, ``force_closure`` bool; optional ``seed``,
        ``segmentation_id`` (of the same object) and ``T_object_part`` (4, 4) rigid.
        """
        items = [dict(r) for r in rows]
        if not items:
            return []
        _require_rigid(np.stack([np.asarray(r["T_part_tcp"], dtype=np.float64) for r in items]),
                       "T_part_tcp of grasp rows")
        ids = []
        with self.transaction():
            categories: dict[int, CategoryRow] = {}
            hands: set[str] = set()
            for r in items:
                oid = int(r["object_id"])
                if oid not in categories:
                    categories[oid] = self.get_category(self.get_object(oid).category)
                if r["part_name"] not in categories[oid].part_names:
                    raise ValueError(
                        f"{r['part_name']!r} is not a part of {categories[oid].name!r}"
                    )
                if r["hand"] not in hands:
                    hands.add(self.get_hand(r["hand"]).name)
                sid = r.get("segmentation_id")
                if sid is not None and self.get_segmentation(sid).object_id != oid:
                    raise ValueError(f"segmentation {sid} is not of object {oid}")
                points = np.asarray(r["contact_points"], dtype=np.float64).reshape(-1, 3)
                normals = np.asarray(r["contact_normals"], dtype=np.float64).reshape(-1, 3)
                if points.shape != normals.shape:
                    raise ValueError("contact_points and contact_normals differ in shape")
                contacts = np.concatenate([points, normals], axis=1)
                joints = np.asarray(r["joints"], dtype=np.float64).reshape(-1)
                eps = float(r["epsilon"])
                if not (np.isfinite(eps) and eps >= 0):
                    raise ValueError(f"epsilon must be finite and >= 0, got {eps}")
                if not (np.isfinite(contacts).all() and np.isfinite(joints).all()):
                    raise ValueError("contacts and joints must be finite")
                T_op = r.get("T_object_part")
                if T_op is not None and not codec.is_rigid(np.asarray(T_op, dtype=np.float64)):
                    raise ValueError("T_object_part is not rigid")
                seed = r.get("seed")
                cur = self._exec(
                    "INSERT INTO grasps(object_id, segmentation_id, part_name, hand, T_part_tcp,"
                    " T_object_part, joints, contacts, epsilon, force_closure, seed, created_at)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (oid, r.get("segmentation_id"), r["part_name"], r["hand"],
                     codec.transform_to_blob(r["T_part_tcp"]),
                     None if T_op is None else codec.transform_to_blob(T_op),
                     codec.float64_to_blob(joints), codec.float64_to_blob(contacts, (6,)),
                     eps, int(bool(r["force_closure"])), None if seed is None else int(seed),
                     self._now()),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def get_grasp(self, grasp_id: int) -> GraspRow:
        """The grasp ``grasp_id``; ``NotFound`` if absent."""
        r = self._one("SELECT * FROM grasps WHERE id = ?", (int(grasp_id),))
        if r is None:
            raise NotFound(f"no grasp with id {grasp_id}")
        return _grasp_row(r)

    def list_grasps(
        self,
        object_id: int | None = None,
        part: str | None = None,
        hand: str | None = None,
        *,
        segmentation_id: int | None = None,
    ) -> list[GraspRow]:
        """Grasps by id, filtered by object, part name, hand and/or segmentation."""
        where, args = _filters(
            ("object_id", object_id), ("part_name", part), ("hand", hand),
            ("segmentation_id", segmentation_id),
        )
        rows = self._all(f"SELECT * FROM grasps{where} ORDER BY id", args)
        return [_grasp_row(r) for r in rows]

    # --------------------------------------------------------------- templates

    def add_templates(self, rows: Iterable[Mapping[str, Any]]) -> list[int]:
        """Store template grasps (one transaction); return their ids in order.

        Each row: ``category``, ``part_name`` (in its vocabulary), ``hand``,
        ``T_part_tcp`` (4, 4) rigid, ``transferability`` (finite), ``q0``,
        ``q2``, ``sc`` in [0, 1], ``q1`` >= 0, ``optimised`` bool; optional
        ``part_touch`` in [0, 1] (default None: not measured),
        ``T_part_tcp_initial`` (default ``T_part_tcp``), ``functional_label``
        and ``tasks`` (default: the vocabulary's), ``seed``, ``source_grasp_id``.
        """
        items = [dict(r) for r in rows]
        if not items:
            return []
        for r in items:
            r.setdefault("T_part_tcp_initial", r["T_part_tcp"])
        _require_rigid(np.stack([
            np.stack([np.asarray(r["T_part_tcp"], dtype=np.float64),
                      np.asarray(r["T_part_tcp_initial"], dtype=np.float64)])
            for r in items
        ]), "T_part_tcp(_initial) of template rows")
        q = np.array([[r["transferability"], r["q0"], r["q1"], r["q2"], r["sc"]] for r in items],
                     dtype=np.float64)
        ok = np.isfinite(q).all(axis=1) & (q[:, 2] >= 0)
        ok &= ((q[:, [1, 3, 4]] >= 0) & (q[:, [1, 3, 4]] <= 1)).all(axis=1)
        if not ok.all():
            raise ValueError(
                f"template rows {np.flatnonzero(~ok).tolist()}: T must be finite, q0, q2, sc "
                "in [0, 1] and q1 >= 0"
            )
        touch = [r.get("part_touch") for r in items]
        bad = [i for i, t in enumerate(touch)
               if t is not None and not (isinstance(t, numbers.Real) and 0 <= t <= 1)]
        if bad:
            raise ValueError(f"template rows {bad}: part_touch must be None or in [0, 1]")
        ids = []
        with self.transaction():
            cats: dict[str, CategoryRow] = {}
            hands: set[str] = set()
            for r, qr, tr in zip(items, q, touch, strict=True):
                cat = cats.get(r["category"]) or self.get_category(r["category"])
                cats[cat.name] = cat
                spec = cat.part(r["part_name"]) if r["part_name"] in cat.part_names else None
                if spec is None:
                    raise ValueError(f"{r['part_name']!r} is not a part of {cat.name!r}")
                if r["hand"] not in hands:
                    hands.add(self.get_hand(r["hand"]).name)
                label = _check_label(r.get("functional_label") or spec.functional_label)
                tasks = spec.tasks if r.get("tasks") is None else _check_tasks(r["tasks"])
                seed, src = r.get("seed"), r.get("source_grasp_id")
                cur = self._exec(
                    "INSERT INTO templates(category, part_name, functional_label, tasks, hand,"
                    " T_part_tcp, T_part_tcp_initial, transferability, q0, q1, q2, sc,"
                    " optimised, seed, source_grasp_id, created_at, part_touch)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (cat.name, r["part_name"], label, codec.to_json(list(tasks)), r["hand"],
                     codec.transform_to_blob(r["T_part_tcp"]),
                     codec.transform_to_blob(r["T_part_tcp_initial"]), *map(float, qr),
                     int(bool(r["optimised"])), None if seed is None else int(seed),
                     None if src is None else int(src), self._now(),
                     None if tr is None else float(tr)),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def get_template(self, template_id: int) -> TemplateRow:
        """The template ``template_id``; ``NotFound`` if absent."""
        r = self._one("SELECT * FROM templates WHERE id = ?", (int(template_id),))
        if r is None:
            raise NotFound(f"no template with id {template_id}")
        return _template_row(r)

    def query_templates(
        self,
        *,
        category: str,
        part: str | None = None,
        task: str | None = None,
        hand: str | None = None,
        functional_label: str | None = None,
        limit: int = 50,
        offset: int = 0,
    ) -> list[TemplateRow]:
        """Templates of a category, best first (``transferability`` descending, then id).

        ``task`` keeps templates whose task list contains it. ``limit`` /
        ``offset`` page through the ordered list.
        """
        if limit < 0 or offset < 0:
            raise ValueError("limit and offset must be >= 0")
        where, args = _filters(
            ("category", category), ("part_name", part), ("hand", hand),
            ("functional_label", functional_label),
        )
        if task is not None:
            where += " AND EXISTS (SELECT 1 FROM json_each(templates.tasks) WHERE value = ?)"
            args.append(task)
        rows = self._all(
            f"SELECT * FROM templates{where} ORDER BY transferability DESC, id LIMIT ? OFFSET ?",
            [*args, int(limit), int(offset)],
        )
        return [_template_row(r) for r in rows]

    def delete_templates(
        self, *, category: str, hand: str | None = None, part: str | None = None
    ) -> int:
        """Delete a category's templates (optionally of one hand / part); return how many."""
        where, args = _filters(("category", category), ("hand", hand), ("part_name", part))
        with self.transaction():
            return self._exec(f"DELETE FROM templates{where}", args).rowcount

    # ----------------------------------------------------------------- weights

    def set_weights(
        self,
        w: Sequence[float] | np.ndarray,
        *,
        fit_quality: float,
        n_samples: int,
        data: Mapping[str, Any] | None = None,
        category: str | None = None,
    ) -> int:
        """Store a new set of weights ``w`` (3,) of eq. (3); return its id.

        ``category`` None stores the set used for every category without its
        own. ``fit_quality`` is the fit's score (e.g. correlation with sc);
        ``data`` describes the data it was fitted on. Earlier sets are kept.
        """
        wa = np.asarray(w, dtype=np.float64)
        if wa.shape != (3,) or not np.isfinite(wa).all() or not np.isfinite(fit_quality):
            raise ValueError(f"w must be 3 finite numbers and fit_quality finite, got {wa}")
        with self.transaction():
            if category is not None:
                self.get_category(category)
            cur = self._exec(
                "INSERT INTO transfer_weights(category, w0, w1, w2, fit_quality, n_samples, data,"
                " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (category, *map(float, wa), float(fit_quality), int(n_samples),
                 codec.to_json(codec.as_mapping(data)), self._now()),
            )
            return int(cur.lastrowid)

    def get_weights(self, category: str | None = None) -> WeightsRow:
        """Latest weights for ``category``, else the latest global set; ``NotFound`` if none."""
        r = None
        if category is not None:
            r = self._one(
                "SELECT * FROM transfer_weights WHERE category = ? ORDER BY id DESC LIMIT 1",
                (category,),
            )
        if r is None:
            r = self._one(
                "SELECT * FROM transfer_weights WHERE category IS NULL ORDER BY id DESC LIMIT 1"
            )
        if r is None:
            raise NotFound(f"no transferability weights stored (category {category!r})")
        return WeightsRow(
            id=r["id"], category=r["category"],
            w=_readonly(np.array([r["w0"], r["w1"], r["w2"]], dtype=np.float64)),
            fit_quality=r["fit_quality"], n_samples=r["n_samples"],
            data=codec.from_json(r["data"]), created_at=r["created_at"],
        )

    # ------------------------------------------------------------- evaluations

    def add_evaluation(
        self,
        kind: str,
        metrics: Mapping[str, Any],
        *,
        category: str | None = None,
        hand: str | None = None,
        params: Mapping[str, Any] | None = None,
    ) -> int:
        """Store an evaluation result (``metrics``: JSON object of numbers); return its id."""
        if not isinstance(metrics, Mapping):
            raise ValueError("metrics must be a mapping of names to numbers")
        with self.transaction():
            if category is not None:
                self.get_category(category)
            if hand is not None:
                self.get_hand(hand)
            cur = self._exec(
                "INSERT INTO evaluations(kind, category, hand, metrics, params, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                (kind, category, hand, codec.to_json(dict(metrics)),
                 codec.to_json(codec.as_mapping(params)), self._now()),
            )
            return int(cur.lastrowid)

    def list_evaluations(
        self, *, kind: str | None = None, category: str | None = None, hand: str | None = None
    ) -> list[EvaluationRow]:
        """Evaluation results, oldest first, optionally filtered."""
        where, args = _filters(("kind", kind), ("category", category), ("hand", hand))
        rows = self._all(f"SELECT * FROM evaluations{where} ORDER BY id", args)
        return [
            EvaluationRow(
                id=r["id"], kind=r["kind"], category=r["category"], hand=r["hand"],
                metrics=codec.from_json(r["metrics"]), params=codec.from_json(r["params"]),
                created_at=r["created_at"],
            )
            for r in rows
        ]

    # -------------------------------------------------------------------- jobs

    def create_job(
        self, kind: str, params: Mapping[str, Any] | None = None, *, total: int | None = None
    ) -> int:
        """Queue a job; return its id."""
        now = self._now()
        with self.transaction():
            cur = self._exec(
                "INSERT INTO jobs(kind, params, progress_total, created_at, updated_at)"
                " VALUES (?, ?, ?, ?, ?)",
                (kind, codec.to_json(codec.as_mapping(params)),
                 None if total is None else int(total), now, now),
            )
            return int(cur.lastrowid)

    def get_job(self, job_id: int) -> JobRow:
        """The job ``job_id``; ``NotFound`` if absent."""
        r = self._one("SELECT * FROM jobs WHERE id = ?", (int(job_id),))
        if r is None:
            raise NotFound(f"no job with id {job_id}")
        return _job_row(r)

    def list_jobs(self, status: str | None = None, *, kind: str | None = None) -> list[JobRow]:
        """Jobs by id, optionally of one status / kind."""
        if status is not None and status not in JOB_STATUSES:
            raise ValueError(f"status must be one of {JOB_STATUSES}, got {status!r}")
        where, args = _filters(("status", status), ("kind", kind))
        return [_job_row(r) for r in self._all(f"SELECT * FROM jobs{where} ORDER BY id", args)]

    def update_job(self, job_id: int, **fields: Any) -> JobRow:
        """Update ``status``, ``progress_done``, ``progress_total``, ``error``, ``result``
        (JSON-able) or ``worker`` of an unfinished job; return the updated row.

        Setting status ``running`` also records a heartbeat. A finished job
        (done, failed, cancelled) cannot change: ``ValueError``.
        """
        unknown = set(fields) - _JOB_FIELDS
        if unknown:
            raise ValueError(f"unknown job fields {sorted(unknown)}")
        if "status" in fields and fields["status"] not in JOB_STATUSES:
            raise ValueError(f"status must be one of {JOB_STATUSES}, got {fields['status']!r}")
        now = self._now()
        values = dict(fields)
        if "result" in values:
            values["result"] = codec.to_json(values["result"])
        if values.get("status") == "running":
            values["heartbeat_at"] = now
        values["updated_at"] = now
        sets = ", ".join(f"{k} = ?" for k in values)
        with self.transaction():
            job = self.get_job(job_id)
            if job.finished:
                raise ValueError(f"job {job_id} is {job.status}; it cannot change any more")
            self._exec(f"UPDATE jobs SET {sets} WHERE id = ?", (*values.values(), job.id))
            return self.get_job(job_id)

    def claim_job(self, worker: str, *, kinds: Iterable[str] | None = None) -> JobRow | None:
        """Atomically take the oldest queued job (of ``kinds``) for ``worker``; None if none."""
        now = self._now()
        kinds = None if kinds is None else list(kinds)
        extra = f" AND kind IN ({','.join('?' * len(kinds))})" if kinds else ""
        with self.transaction():
            r = self._one(
                f"SELECT id FROM jobs WHERE status = 'queued'{extra} ORDER BY id LIMIT 1",
                kinds or (),
            )
            if r is None:
                return None
            self._exec(
                "UPDATE jobs SET status = 'running', worker = ?, heartbeat_at = ?, updated_at = ?"
                " WHERE id = ?", (worker, now, now, r["id"]),
            )
            return self.get_job(r["id"])

    def heartbeat(
        self, job_id: int, *, done: int | None = None, total: int | None = None
    ) -> JobRow:
        """Record that a running job is alive (and its progress); return the row.

        Workers should stop when the returned row has ``cancel_requested``.
        """
        now = self._now()
        with self.transaction():
            cur = self._exec(
                "UPDATE jobs SET heartbeat_at = ?, updated_at = ?,"
                " progress_done = COALESCE(?, progress_done),"
                " progress_total = COALESCE(?, progress_total)"
                " WHERE id = ? AND status = 'running'",
                (now, now, done, total, int(job_id)),
            )
            job = self.get_job(job_id)
            if cur.rowcount == 0:
                raise ValueError(f"job {job_id} is {job.status}, not running")
            return job

    def request_cancel(self, job_id: int) -> JobRow:
        """Cancel a job: a queued one at once, a running one when its worker sees the flag.

        A finished job is returned unchanged.
        """
        now = self._now()
        with self.transaction():
            job = self.get_job(job_id)
            if job.status == "queued":
                self._exec(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, updated_at = ?"
                    " WHERE id = ?", (now, job.id),
                )
            elif job.status == "running":
                self._exec(
                    "UPDATE jobs SET cancel_requested = 1, updated_at = ? WHERE id = ?",
                    (now, job.id),
                )
            return self.get_job(job_id)

    def fail_stale_jobs(self, timeout_s: float) -> list[int]:
        """Mark running jobs without a heartbeat for ``timeout_s`` seconds as failed.

        Returns their ids (e.g. call at server start: their worker died).
        """
        now = self._now()
        with self.transaction():
            ids = [r["id"] for r in self._all(
                "SELECT id FROM jobs WHERE status = 'running' AND"
                " COALESCE(heartbeat_at, updated_at) < ? ORDER BY id", (now - float(timeout_s),),
            )]
            self._conn.executemany(
                "UPDATE jobs SET status = 'failed', error = ?, updated_at = ? WHERE id = ?",
                [(f"no heartbeat for {timeout_s:g} s (worker gone)", now, i) for i in ids],
            )
        return ids

    # ---------------------------------------------------------------- api keys

    def add_api_key(self, key_hash: str, role: str, *, label: str = "") -> int:
        """Store the hash of an API key with its role; return its id."""
        if not isinstance(key_hash, str) or not key_hash:
            raise ValueError("key_hash must be a non-empty string")
        if role not in API_ROLES:
            raise ValueError(f"role must be one of {API_ROLES}, got {role!r}")
        with self.transaction():
            if self.find_api_key(key_hash) is not None:
                raise AlreadyExists("this API key hash is already stored")
            cur = self._exec(
                "INSERT INTO api_keys(key_hash, role, label, created_at) VALUES (?, ?, ?, ?)",
                (key_hash, role, label, self._now()),
            )
            return int(cur.lastrowid)

    def find_api_key(self, key_hash: str) -> ApiKeyRow | None:
        """The key with this hash (revoked ones too; check ``.revoked``), or None."""
        r = self._one("SELECT * FROM api_keys WHERE key_hash = ?", (key_hash,))
        return None if r is None else ApiKeyRow(**dict(r))

    def list_api_keys(self) -> list[ApiKeyRow]:
        """All API keys by id (hashes only)."""
        return [ApiKeyRow(**dict(r)) for r in self._all("SELECT * FROM api_keys ORDER BY id")]

    def revoke_api_key(self, key_id: int) -> None:
        """Revoke a key (idempotent: keeps the first revocation time); ``NotFound`` if absent."""
        with self.transaction():
            cur = self._exec(
                "UPDATE api_keys SET revoked_at = COALESCE(revoked_at, ?) WHERE id = ?",
                (self._now(), int(key_id)),
            )
            if cur.rowcount == 0:
                raise NotFound(f"no API key with id {key_id}")

    # ------------------------------------------------------------------ counts

    _COUNTED = ("categories", "objects", "meshes", "segmentations", "parts", "hands", "grasps",
                "templates", "evaluations", "jobs", "api_keys")

    def counts(self) -> dict[str, int]:
        """Number of rows of each main table, for ``partgrasp db info``."""
        return {t: int(self._one(f"SELECT COUNT(*) FROM {t}")[0]) for t in self._COUNTED}

    # ------------------------------------------------------------------- check

    def check(self) -> list[str]:
        """Integrity and project invariants; returns one line per problem (empty = fine).

        Runs ``PRAGMA integrity_check`` and ``PRAGMA foreign_key_check`` and
        verifies what SQL constraints cannot express (see ``db.checks``).
        """
        from db.checks import check_connection

        with self._lock:
            if self._conn.in_transaction:  # called inside transaction(): check what it sees
                return check_connection(self._conn)
            self._conn.execute("BEGIN")  # one consistent snapshot
            try:
                return check_connection(self._conn)
            finally:
                self._conn.execute("ROLLBACK")


# ------------------------------------------------------------------ helpers


def _create_private(path: Path) -> None:
    """Create a missing database file readable by its owner only (0600).

    SQLite creates the ``-wal`` and ``-shm`` files with the database file's
    mode, so they are private too. An existing file keeps its mode (logged if
    others may read it).
    """
    if str(path) == ":memory:" or str(path).startswith("file:"):
        return
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
    except FileExistsError:
        if path.stat().st_mode & 0o077:
            logger.info("%s may be read by other users (mode %o); chmod 600 it",
                           path, path.stat().st_mode & 0o777)
    except OSError:  # e.g. a missing folder: sqlite3.connect reports it
        pass


def _filters(*pairs: tuple[str, Any]) -> tuple[str, list[Any]]:
    """``WHERE a = ? AND ...`` for the pairs whose value is not None."""
    cols = [(c, v) for c, v in pairs if v is not None]
    if not cols:
        return " WHERE 1", []
    return " WHERE " + " AND ".join(f"{c} = ?" for c, _ in cols), [v for _, v in cols]


def _require_rigid(Ts: np.ndarray, what: str) -> None:
    """Raise ``ValueError`` naming the rows of ``Ts`` (N, ..., 4, 4) that are not rigid."""
    if Ts.shape[-2:] != (4, 4):
        raise ValueError(f"{what}: transforms must be (4, 4), got {Ts.shape[-2:]}")
    ok = codec.is_rigid(Ts.reshape(-1, 4, 4)).reshape(len(Ts), -1).all(axis=1)
    bad = np.flatnonzero(~ok)
    if bad.size:
        raise ValueError(f"{what} {bad.tolist()} not rigid")


def _check_label(label: str) -> str:
    if label not in FUNCTIONAL_LABELS:
        raise ValueError(f"functional label must be one of {FUNCTIONAL_LABELS}, got {label!r}")
    return label


def _check_tasks(tasks: Iterable[str]) -> tuple[str, ...]:
    if isinstance(tasks, str):
        raise ValueError("tasks must be a list of strings, not one string")
    out = tuple(tasks)
    if not all(isinstance(t, str) and t for t in out):
        raise ValueError(f"tasks must be non-empty strings, got {out}")
    return out


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _decode_mesh(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    from planner.mesh_io import mesh_from_ply_bytes

    return mesh_from_ply_bytes(data)


def _object_row(r: sqlite3.Row) -> ObjectRow:
    gt = r["gt_face_part"]
    names = codec.from_json(r["gt_part_names"])
    return ObjectRow(
        id=r["id"], name=r["name"], category=r["category"], source=r["source"],
        mesh_sha256=r["mesh_sha256"], n_vertices=r["n_vertices"], n_faces=r["n_faces"],
        extents=_readonly(np.array([r["extent_x"], r["extent_y"], r["extent_z"]])),
        params=codec.from_json(r["params"]),
        gt_face_part=None if gt is None else codec.blob_to_int32(gt),
        gt_part_names=None if names is None else tuple(names),
        current_segmentation_id=r["current_segmentation_id"], version=r["version"],
        created_at=r["created_at"], status=r["status"],
        missing_parts=tuple(codec.from_json(r["missing_parts"]) or ())
        if r["status"] == OBJECT_STATUSES[4] else (),
    )


def _segmentation_row(r: sqlite3.Row) -> SegmentationRow:
    sdf = r["face_sdf"]
    return SegmentationRow(
        id=r["id"], object_id=r["object_id"], mode=r["mode"], params=codec.from_json(r["params"]),
        n_faces=r["n_faces"], n_segments=r["n_segments"],
        face_segment=codec.blob_to_int32(r["face_segment"]),
        face_sdf=None if sdf is None else codec.blob_to_float64(sdf),
        version=r["version"], created_at=r["created_at"], updated_at=r["updated_at"],
    )


def _part_row(r: sqlite3.Row) -> PartRow:
    return PartRow(
        id=r["id"], segmentation_id=r["segmentation_id"], object_id=r["object_id"],
        name=r["name"], segment_ids=tuple(codec.from_json(r["segment_ids"])),
        functional_label=r["functional_label"], grasp_prohibited=bool(r["grasp_prohibited"]),
        tasks=tuple(codec.from_json(r["tasks"])),
    )


def _hand_row(r: sqlite3.Row) -> HandRow:
    return HandRow(
        name=r["name"], urdf_path=r["urdf_path"], descriptor=codec.from_json(r["descriptor"]),
        created_at=r["created_at"],
    )


def _grasp_row(r: sqlite3.Row) -> GraspRow:
    contacts = codec.blob_to_float64(r["contacts"], (6,))
    T_op = r["T_object_part"]
    return GraspRow(
        id=r["id"], object_id=r["object_id"], segmentation_id=r["segmentation_id"],
        part_name=r["part_name"], hand=r["hand"],
        T_part_tcp=codec.blob_to_transform(r["T_part_tcp"]),
        T_object_part=None if T_op is None else codec.blob_to_transform(T_op),
        joints=codec.blob_to_float64(r["joints"]),
        contact_points=contacts[:, :3], contact_normals=contacts[:, 3:],
        epsilon=r["epsilon"], force_closure=bool(r["force_closure"]), seed=r["seed"],
        created_at=r["created_at"],
    )


def _template_row(r: sqlite3.Row) -> TemplateRow:
    return TemplateRow(
        id=r["id"], category=r["category"], part_name=r["part_name"],
        functional_label=r["functional_label"], tasks=tuple(codec.from_json(r["tasks"])),
        hand=r["hand"], T_part_tcp=codec.blob_to_transform(r["T_part_tcp"]),
        T_part_tcp_initial=codec.blob_to_transform(r["T_part_tcp_initial"]),
        transferability=r["transferability"], q0=r["q0"], q1=r["q1"], q2=r["q2"], sc=r["sc"],
        part_touch=r["part_touch"], optimised=bool(r["optimised"]), seed=r["seed"],
        source_grasp_id=r["source_grasp_id"],
        created_at=r["created_at"],
    )


def _job_row(r: sqlite3.Row) -> JobRow:
    return JobRow(
        id=r["id"], kind=r["kind"], params=codec.from_json(r["params"]), status=r["status"],
        cancel_requested=bool(r["cancel_requested"]), progress_done=r["progress_done"],
        progress_total=r["progress_total"], worker=r["worker"], heartbeat_at=r["heartbeat_at"],
        error=r["error"], result=codec.from_json(r["result"]), created_at=r["created_at"],
        updated_at=r["updated_at"],
    )
