"""Consistency checks of a PartGrasp database beyond what SQL constraints enforce.

``check_connection`` returns one human-readable line per problem (empty list =
fine). The store's writers validate the same rules, so a problem here means
the file was edited by other means (raw SQL, a crashed tool, disk damage) or
the rules changed after the data was written.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Iterable

import numpy as np

from db import codec
from db.faults import check_lines
from planner.categories import FUNCTIONAL_LABELS

FIRST_FINDINGS = 10
"""Findings of the limited integrity check run when the full one aborts."""

_LABELS_SQL = "(" + ", ".join(f"'{label}'" for label in FUNCTIONAL_LABELS) + ")"


def check_connection(conn: sqlite3.Connection) -> list[str]:
    """Run every check on ``conn`` and return the problems found.

    A check that cannot read its tables (a damaged page, a truncated file)
    becomes one problem naming the check and SQLite's error; the other checks
    still run, so the list shows all the damage that can be seen.
    """
    problems: list[str] = []
    for check in _CHECKS:
        found: list[str] = []
        try:
            for problem in check(conn):
                found.append(problem)
        except sqlite3.DatabaseError as exc:
            found.append(f"{check.__name__.lstrip('_')} check: SQLite could not read the "
                         f"data ({exc})")
        except (ValueError, TypeError) as exc:  # bytes SQLite returned but nothing can decode
            found.append(f"{check.__name__.lstrip('_')} check: undecodable data "
                         f"({type(exc).__name__}: {exc})")
        problems.extend(found)
    return problems


def _integrity(conn: sqlite3.Connection) -> Iterable[str]:
    try:
        rows = conn.execute("PRAGMA integrity_check").fetchall()
    except sqlite3.DatabaseError as exc:
        # Some damage makes the full check abort; a check that stops after its first
        # findings often finishes and says where the damage is.
        rows = [(f"the full integrity_check stopped: {exc}",)]
        for limit in (FIRST_FINDINGS, 1):
            try:
                rows[:0] = conn.execute(f"PRAGMA integrity_check({limit})").fetchall()
                break
            except sqlite3.DatabaseError:
                continue
    for (msg,) in rows:
        if msg != "ok":
            for line in check_lines(msg):
                yield f"integrity_check: {line}"


def _foreign_keys(conn: sqlite3.Connection) -> Iterable[str]:
    for table, rowid, parent, fkid in conn.execute("PRAGMA foreign_key_check").fetchall():
        yield f"{table} row {rowid}: foreign key {fkid} refers to a missing {parent} row"


_BLOB_COLUMNS = (
    ("meshes", "data"), ("objects", "gt_face_part"), ("segmentations", "face_segment"),
    ("segmentations", "face_sdf"), ("grasps", "T_part_tcp"), ("grasps", "T_object_part"),
    ("grasps", "joints"), ("grasps", "contacts"), ("templates", "T_part_tcp"),
    ("templates", "T_part_tcp_initial"),
)


def _blob_types(conn: sqlite3.Connection) -> Iterable[str]:
    """Array columns must hold BLOBs (SQL such as ``data || x'00'`` turns them into TEXT)."""
    for table, col in _BLOB_COLUMNS:
        for (rowid,) in conn.execute(
            f"SELECT rowid FROM {table} WHERE typeof({col}) NOT IN ('blob', 'null')"
        ):
            yield f"{table} row {rowid}: {col} is not a BLOB"


def _meshes(conn: sqlite3.Connection) -> Iterable[str]:
    from planner.mesh_io import mesh_from_ply_bytes

    decoded: dict[str, np.ndarray] = {}
    for sha, data, n_v, n_f in conn.execute(
        "SELECT sha256, CAST(data AS BLOB), n_vertices, n_faces FROM meshes"
    ):
        if codec.sha256_hex(data) != sha:
            yield f"mesh {sha[:12]}: BLOB does not match its sha256 content hash"
            continue
        try:
            v, f = mesh_from_ply_bytes(data)
        except ValueError as exc:
            yield f"mesh {sha[:12]}: unreadable PLY ({exc})"
            continue
        if (len(v), len(f)) != (n_v, n_f):
            yield f"mesh {sha[:12]}: has {len(v)} vertices / {len(f)} faces, row says {n_v}/{n_f}"
        decoded[sha] = v.max(axis=0) - v.min(axis=0) if len(v) else np.zeros(3)
    for oid, name, sha, n_v, n_f, mv, mf, ex, ey, ez in conn.execute(
        "SELECT o.id, o.name, o.mesh_sha256, o.n_vertices, o.n_faces, m.n_vertices, m.n_faces,"
        " o.extent_x, o.extent_y, o.extent_z FROM objects o JOIN meshes m"
        " ON m.sha256 = o.mesh_sha256"
    ):
        if (n_v, n_f) != (mv, mf):
            yield f"object {oid} ({name}): counts {n_v}/{n_f} differ from its mesh's {mv}/{mf}"
        ext = decoded.get(sha)
        if ext is not None and np.abs(ext - np.array([ex, ey, ez])).max() > codec.TOL.extent:
            yield f"object {oid} ({name}): stored extents differ from its mesh's"


def _objects(conn: sqlite3.Connection) -> Iterable[str]:
    vocab = _vocabularies(conn)
    for oid, cat, n_f, blob, names_json in conn.execute(
        "SELECT id, category, n_faces, CAST(gt_face_part AS BLOB), gt_part_names FROM objects"
        " WHERE gt_face_part IS NOT NULL"
    ):
        names = _json_list(names_json)
        if names is None or not all(n in vocab.get(cat, ()) for n in names):
            yield f"object {oid}: ground-truth part names {names_json} not in {cat!r} vocabulary"
            continue
        if len(blob) != 4 * n_f:
            yield f"object {oid}: ground-truth BLOB has {len(blob)} bytes for {n_f} faces"
            continue
        gt = codec.blob_to_int32(blob)
        if gt.size and (gt.min() < -1 or gt.max() >= len(names)):
            yield f"object {oid}: ground-truth part index outside [-1, {len(names)})"
    for (oid,) in conn.execute(
        "SELECT o.id FROM objects o JOIN segmentations s ON s.id = o.current_segmentation_id"
        " WHERE s.object_id != o.id"
    ):
        yield f"object {oid}: current segmentation belongs to another object"


def _segmentations(conn: sqlite3.Connection) -> Iterable[str]:
    for sid, n_f, obj_f, n_seg, seg_blob, sdf_blob, params in conn.execute(
        "SELECT s.id, s.n_faces, o.n_faces, s.n_segments, CAST(s.face_segment AS BLOB),"
        " CAST(s.face_sdf AS BLOB), s.params"
        " FROM segmentations s JOIN objects o ON o.id = s.object_id"
    ):
        if n_f != obj_f:
            yield f"segmentation {sid}: {n_f} faces but its object has {obj_f}"
        if len(seg_blob) != 4 * obj_f:
            yield (f"segmentation {sid}: segment BLOB has {len(seg_blob)} bytes, expected "
                   f"{4 * obj_f} (int32 per face)")
        else:
            seg = codec.blob_to_int32(seg_blob)
            if seg.size and (seg.min() < 0 or seg.max() >= n_seg):
                yield f"segmentation {sid}: segment ids outside [0, {n_seg})"
        if sdf_blob is not None:
            if len(sdf_blob) != 8 * obj_f:
                yield (f"segmentation {sid}: SDF BLOB has {len(sdf_blob)} bytes, expected "
                       f"{8 * obj_f} (float64 per face)")
            elif not np.isfinite(codec.blob_to_float64(sdf_blob)).all():
                yield f"segmentation {sid}: SDF has non-finite values"
        if not isinstance(json.loads(params), dict):
            yield f"segmentation {sid}: params is not a JSON object"


def _parts(conn: sqlite3.Connection) -> Iterable[str]:
    vocab = _vocabularies(conn)
    used: dict[int, dict[int, str]] = {}
    for pid, sid, p_obj, s_obj, cat, name, ids_json, n_seg, label, tasks in conn.execute(
        "SELECT p.id, p.segmentation_id, p.object_id, s.object_id, o.category, p.name,"
        " p.segment_ids, s.n_segments, p.functional_label, p.tasks FROM parts p"
        " JOIN segmentations s ON s.id = p.segmentation_id JOIN objects o ON o.id = s.object_id"
    ):
        if p_obj != s_obj:
            yield f"part {pid}: object {p_obj} but its segmentation is of object {s_obj}"
        if name not in vocab.get(cat, ()):
            yield f"part {pid}: name {name!r} is not in the {cat!r} vocabulary"
        if label not in FUNCTIONAL_LABELS:
            yield f"part {pid}: invalid functional label {label!r}"
        if not _is_str_list(tasks):
            yield f"part {pid}: tasks {tasks} is not a JSON list of strings"
        ids = _json_list(ids_json)
        if not ids or not all(isinstance(i, int) and 0 <= i < n_seg for i in ids):
            yield f"part {pid}: segment ids {ids_json} not a non-empty list in [0, {n_seg})"
            continue
        owners = used.setdefault(sid, {})
        for i in ids:
            if i in owners:
                yield f"segmentation {sid}: segment {i} is in parts {owners[i]!r} and {name!r}"
            owners[i] = name


def _grasps(conn: sqlite3.Connection) -> Iterable[str]:
    vocab = _vocabularies(conn)
    rows = conn.execute(
        "SELECT g.id, o.category, g.part_name, CAST(g.T_part_tcp AS BLOB),"
        " CAST(g.T_object_part AS BLOB), CAST(g.joints AS BLOB), CAST(g.contacts AS BLOB),"
        " g.epsilon FROM grasps g JOIN objects o ON o.id = g.object_id"
    ).fetchall()
    for gid, cat, part, _, _, joints, contacts, eps in rows:
        if part not in vocab.get(cat, ()):
            yield f"grasp {gid}: part {part!r} is not in the {cat!r} vocabulary"
        if len(joints) % 8 or len(contacts) % 48:
            yield f"grasp {gid}: joints/contacts BLOB length is not whole float64 rows"
        elif not (np.isfinite(codec.blob_to_float64(joints)).all()
                  and np.isfinite(codec.blob_to_float64(contacts)).all()):
            yield f"grasp {gid}: non-finite joints or contacts"
        if eps is None or not np.isfinite(eps) or eps < 0:
            yield f"grasp {gid}: epsilon {eps} is not finite and >= 0"
    yield from _rigid("grasp", [(r[0], "T_part_tcp", r[3]) for r in rows])
    yield from _rigid("grasp", [(r[0], "T_object_part", r[4]) for r in rows if r[4] is not None])


def _templates(conn: sqlite3.Connection) -> Iterable[str]:
    vocab = _vocabularies(conn)
    rows = conn.execute(
        "SELECT id, category, part_name, functional_label, tasks, CAST(T_part_tcp AS BLOB),"
        " CAST(T_part_tcp_initial AS BLOB), transferability, q0, q1, q2, sc FROM templates"
    ).fetchall()
    for tid, cat, part, label, tasks, _, _, t, q0, q1, q2, sc in rows:
        if part not in vocab.get(cat, ()):
            yield f"template {tid}: part {part!r} is not in the {cat!r} vocabulary"
        if label not in FUNCTIONAL_LABELS:
            yield f"template {tid}: invalid functional label {label!r}"
        if not _is_str_list(tasks):
            yield f"template {tid}: tasks {tasks} is not a JSON list of strings"
        q = np.array([t, q0, q1, q2, sc], dtype=np.float64)
        if not np.isfinite(q).all():
            yield f"template {tid}: non-finite T or q values"
        elif not (0 <= q0 <= 1 and 0 <= q2 <= 1 and 0 <= sc <= 1 and q1 >= 0):
            yield f"template {tid}: q0, q2, sc must lie in [0, 1] and q1 >= 0"
    yield from _rigid("template", [(r[0], "T_part_tcp", r[5]) for r in rows])
    yield from _rigid("template", [(r[0], "T_part_tcp_initial", r[6]) for r in rows])
    for (tid,) in conn.execute(
        "SELECT t.id FROM templates t"
        " WHERE NOT EXISTS (SELECT 1 FROM hands h WHERE h.name = t.hand)"
        " OR NOT EXISTS (SELECT 1 FROM categories c WHERE c.name = t.category)"
    ):
        yield f"template {tid}: refers to a missing hand or category"


def _service(conn: sqlite3.Connection) -> Iterable[str]:
    for wid, *w in conn.execute("SELECT id, w0, w1, w2, fit_quality FROM transfer_weights"):
        if not np.isfinite(np.array(w, dtype=np.float64)).all():
            yield f"transfer_weights {wid}: non-finite weights or fit quality"
    for eid, metrics in conn.execute("SELECT id, metrics FROM evaluations"):
        if not isinstance(json.loads(metrics), dict):
            yield f"evaluation {eid}: metrics is not a JSON object"
    for (jid,) in conn.execute(
        "SELECT id FROM jobs WHERE progress_total IS NOT NULL AND progress_done > progress_total"
    ):
        yield f"job {jid}: progress done exceeds total"
    for (label, n) in conn.execute(
        f"SELECT functional_label, count(*) FROM category_parts"
        f" WHERE functional_label NOT IN {_LABELS_SQL} GROUP BY functional_label"
    ):
        yield f"category_parts: {n} rows with invalid functional label {label!r}"


def _rigid(what: str, items: list[tuple[int, str, bytes]]) -> Iterable[str]:
    """Flag transforms that are not 128-byte rigid 4x4 matrices (checked as one batch)."""
    good = [(i, col, b) for i, col, b in items if b is not None and len(b) == 128]
    for i, col, b in items:
        if b is None or len(b) != 128:
            yield f"{what} {i}: {col} is not 16 float64"
    if not good:
        return
    T = np.frombuffer(b"".join(b for _, _, b in good), dtype="<f8").reshape(-1, 4, 4)
    err = codec.rigid_error(T)
    for k in np.flatnonzero(err > codec.TOL.rigid):
        i, col, _ = good[k]
        yield f"{what} {i}: {col} is not rigid (error {err[k]:.3g})"


def _vocabularies(conn: sqlite3.Connection) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for cat, name in conn.execute("SELECT category, name FROM category_parts"):
        out.setdefault(cat, set()).add(name)
    return out


def _json_list(text: str | None) -> list | None:
    try:
        value = json.loads(text) if text is not None else None
    except ValueError:
        return None
    return value if isinstance(value, list) else None


def _is_str_list(text: str) -> bool:
    value = _json_list(text)
    return value is not None and all(isinstance(t, str) for t in value)


_CHECKS: tuple[Callable[[sqlite3.Connection], Iterable[str]], ...] = (
    _integrity, _foreign_keys, _blob_types, _meshes, _objects, _segmentations, _parts, _grasps,
    _templates, _service,
)
