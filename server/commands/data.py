"""Objects into the store, and a look at it: ``dataset``, ``import``, ``db``, ``objects``."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from server.commands.common import (
    Subparsers,
    UsageError,
    add_units_option,
    bounded,
    checked_category,
    checked_name,
    command,
    group,
    open_store,
    progress_bar,
)
from server.limits import MAX_COUNT, MAX_SEED


def parse_counts(items: Sequence[str] | None) -> dict[str, int] | None:
    """Parse ``CATEGORY=N`` items into a dict, checking names and numbers."""
    if not items:
        return None
    counts: dict[str, int] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--count takes CATEGORY=N, got {item[:80]!r}")
        checked_category(name, "--count")
        try:
            n = int(value)
        except ValueError:
            raise UsageError(f"--count {name}=N: N must be a whole number, got {value[:24]!r}"
                             ) from None
        counts[name] = bounded(n, f"--count {name}=N: N", 0, MAX_COUNT)
    return counts


def cmd_dataset_generate(args: argparse.Namespace) -> int:
    from planner import dataset

    given = parse_counts(args.count) or {}
    bounded(args.seed, "--seed", 0, MAX_SEED)
    bounded(args.resolution, "--resolution", dataset.MIN_RESOLUTION, dataset.MAX_RESOLUTION)
    if args.only and not given:
        raise UsageError("--only needs at least one --count CATEGORY=N")
    counts = given if args.only else {**dataset.default_counts(), **given}
    total = sum(counts.values())
    update, close = progress_bar(total, "generating")
    try:
        objects = dataset.generate_dataset(
            counts, seed=args.seed, resolution=args.resolution, progress=update
        )
    finally:
        close()
    manifest = dataset.write_dataset(objects, Path(args.out), fmt=args.format)
    print(f"wrote {len(objects)} objects to {Path(args.out).resolve()} (manifest {manifest.name})")
    if args.into_db:
        from server import pipeline

        with open_store(args) as store:
            added, skipped = pipeline.store_generated(store, objects)
        print(f"stored {added} objects in {store.path} ({skipped} already there)")
    return 0


IMPORT_WORDING = {
    "units": "--units {value}",
    "keep_largest": "--largest-body",
    "require_watertight": "without --require-watertight",
    "max_faces": "--max-faces {value}",
}
"""How ``partgrasp import`` words the remedies of a refused mesh (``planner.mesh_io``)."""


def cmd_import(args: argparse.Namespace) -> int:
    from planner import mesh_io
    from server import pipeline

    checked_category(args.category)
    name = args.name or Path(args.mesh).stem
    checked_name(name, "--name" if args.name else "--name (default: the file name)",
                 "object name")
    if args.max_faces < 4:  # PARTGRASP_MAX_FACES's bound; the file's size bounds the rest
        raise UsageError(f"--max-faces must be at least 4, got {args.max_faces}")
    limits = mesh_io.ImportLimits(max_faces=args.max_faces)
    try:
        mesh = mesh_io.load_mesh(
            args.mesh,
            units=args.units,
            limits=limits,
            keep_largest=args.largest_body,
            require_watertight=args.require_watertight,
        )
    except mesh_io.MeshImportError as exc:
        raise UsageError(exc.message(IMPORT_WORDING)) from None
    with open_store(args) as store:
        object_id = pipeline.store_imported(store, mesh, name=name, category=args.category)
    for line in mesh.report:
        print(f"  {line}")
    print(
        f"imported {name!r} as object {object_id} ({len(mesh.faces)} faces, "
        f"{'watertight' if mesh.watertight else 'NOT watertight'})"
    )
    return 0


def cmd_db_check(args: argparse.Namespace) -> int:
    from db import DB_FILENAME, StoreDamaged
    from db.store import default_home

    path = (Path(args.home).expanduser() if args.home else default_home()) / DB_FILENAME
    try:
        with open_store(args) as store:
            problems = store.check()
    except StoreDamaged as exc:  # not a database at all, or its header is damaged
        problems = [str(exc)]
    if problems:
        for p in problems:
            print(f"problem: {p}")
        print(f"{path}: {len(problems)} problem(s)")
        return 1
    print(f"{path}: ok (integrity_check, foreign keys and invariants)")
    return 0


def cmd_db_info(args: argparse.Namespace) -> int:
    with open_store(args) as store:  # read everything first: a damaged store is one line
        path, version, counts = store.path, store.schema_version, store.counts()
    print(f"database: {path}")
    print(f"schema version: {version}")
    for key, value in counts.items():
        print(f"{key}: {value}")
    return 0


def cmd_objects_list(args: argparse.Namespace) -> int:
    checked_category(args.category)  # an unknown one is an error, as over REST
    with open_store(args) as store:
        rows = store.list_objects(category=args.category)
    if not rows:
        print("no objects (try: partgrasp dataset generate --out DIR --into-db)")
        return 0
    print(f"{'id':>5}  {'name':<24} {'category':<13} {'faces':>7}  status")
    for r in rows:
        why = f" ({'; '.join(r.review)})" if r.review else ""
        print(f"{r.id:>5}  {r.name:<24} {r.category:<13} {r.n_faces:>7}  {r.status}{why}")
    return 0


def add_parsers(sub: Subparsers) -> None:
    """``dataset generate``, ``import``, ``db check|info``, ``objects list``."""
    dsub = group(sub, "dataset", help="generate the familiar-object data set")
    g = command(
        dsub, "generate", cmd_dataset_generate,
        help="write meshes with per-face ground-truth parts and a manifest",
        description=(
            "Generate watertight meshes (metres, canonical frame) of the familiar-object "
            "categories with the ground-truth part of every face."
        ),
    )
    g.add_argument("--out", required=True, metavar="DIR", help="output folder")
    g.add_argument("--seed", type=int, default=0, help="data set seed (default 0)")
    g.add_argument(
        "--count", action="append", metavar="CATEGORY=N",
        help="objects of a category (repeatable); other categories keep their defaults",
    )
    g.add_argument("--only", action="store_true",
                   help="generate only the categories named with --count")
    g.add_argument("--format", choices=("ply", "obj"), default="ply", help="mesh file format")
    g.add_argument("--resolution", type=int, default=48,
                   help="segments around a circle (default 48)")
    g.add_argument("--into-db", action="store_true", help="also load the objects into the store")

    p = command(
        sub, "import", cmd_import,
        help="import a user's mesh (OBJ, STL, PLY, OFF, GLB) into the store",
        description=(
            "Validate and repair a mesh (duplicate vertices, degenerate faces, winding, small "
            "holes), make one object of its shells (debris dropped, overlapping shells united), "
            "report what was done and store it. What the file declares is checked against the "
            "limits before it is built. Unusable files are refused with a one-line error and "
            "nothing is stored."
        ),
    )
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("--category", required=True, help="category the object belongs to")
    p.add_argument("--name", help="object name (default: the file name)")
    add_units_option(p, help="units of the file")
    p.add_argument("--largest-body", action="store_true",
                   help="keep only the largest body of a mesh with several disconnected "
                        "bodies (default: unite the shells that overlap or touch and keep the "
                        "others as bodies of one object)")
    p.add_argument("--max-faces", type=int, default=500_000, help="face limit (default 500000)")
    p.add_argument("--require-watertight", action="store_true",
                   help="refuse meshes that stay open after repair")

    dbsub = group(sub, "db", help="inspect and check the SQLite store")
    command(dbsub, "check", cmd_db_check,
            help="PRAGMA integrity_check plus the project's invariants",
            description="Exit 0 when the store is sound, 1 listing the problems.")
    command(dbsub, "info", cmd_db_info,
            help="where the store is, its schema version and row counts")

    osub = group(sub, "objects", help="list the objects in the store")
    c = command(osub, "list", cmd_objects_list, help="objects with their status")
    c.add_argument("--category", help="only this category")
