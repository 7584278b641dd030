"""``segment``: SDF segmentation of a mesh file or of a stored object."""

from __future__ import annotations

import argparse

from server.commands.common import (
    Subparsers,
    UsageError,
    add_json_option,
    add_object_option,
    add_units_option,
    command,
    open_store,
    write_json,
)


def segmentation_params(args: argparse.Namespace):
    """The checked ``planner.segmentation.SegmentationParams`` of the options (angle in rad)."""
    import math

    from planner.segmentation import SegmentationParams

    if args.clusters < 1 or args.clusters > 20:
        raise UsageError("--clusters must be between 1 and 20")
    if not 0.0 <= args.smoothing <= 10.0:
        raise UsageError("--smoothing must be between 0 and 10")
    if args.rays < 1 or args.rays > 1000:
        raise UsageError("--rays must be between 1 and 1000")
    if not 0.0 < args.cone_angle < 180.0:
        raise UsageError("--cone-angle must be in (0, 180) degrees")
    return SegmentationParams(
        clusters=args.clusters,
        smoothing=args.smoothing,
        rays=args.rays,
        cone_angle=math.radians(args.cone_angle),
        cgal_compatible=args.cgal_compatible,
    )


def cmd_segment(args: argparse.Namespace) -> int:
    params = segmentation_params(args)
    if (args.mesh is None) == (args.object is None):
        raise UsageError("give either MESH or --object ID")
    if args.mesh is not None:
        if not args.json:
            raise UsageError("segmenting a mesh file needs --json OUT")
        from planner import mesh_io
        from planner.segmentation import segment_mesh

        try:
            mesh = mesh_io.read_mesh(args.mesh, units=args.units)
        except mesh_io.MeshImportError as exc:
            raise UsageError(exc.message({"units": "--units {value}"})) from None
        seg = segment_mesh(mesh.vertices, mesh.faces, params)
        write_json(args.json, seg.to_json_dict())
        print(
            f"{len(mesh.faces)} faces -> {seg.n_segments} segments in "
            f"{seg.time_s['total']:.2f} s; wrote {args.json}"
        )
        return 0

    from server import pipeline

    with open_store(args) as store:
        obj = pipeline.resolve_object(store, args.object)
        result = pipeline.segment_object(store, obj.id, params)
    if args.json:
        write_json(args.json, result.segmentation.to_json_dict())
    named = {k: v for k, v in result.part_of_segment.items() if v is not None}
    print(
        f"object {obj.id} ({obj.name}): {result.segmentation.n_segments} segments, "
        f"{len(named)} mapped to parts, stored as segmentation {result.segmentation_id}"
    )
    for seg_id, part in sorted(result.part_of_segment.items()):
        print(f"  segment {seg_id}: {part or '(for the tutor)'}")
    for reason in result.review:
        print(f"  needs review: {reason}")
    return 0


def add_parsers(sub: Subparsers) -> None:
    """``segment``."""
    p = command(
        sub, "segment", cmd_segment,
        help="segment a mesh into parts with the Shape Diameter Function",
        description=(
            "SDF segmentation after Shapira et al. 2008 / CGAL. With MESH it writes --json OUT; "
            "with --object ID it splits segments where the category's geometry says, names "
            "them with the category's parts and stores both (an object whose naming misses a "
            "part is marked needs_review)."
        ),
    )
    p.add_argument("mesh", nargs="?", metavar="MESH", help="mesh file to segment")
    add_object_option(p, required=False, help="object id or name in the store")
    p.add_argument("--clusters", type=int, default=5, help="Gaussian clusters k (default 5)")
    p.add_argument("--smoothing", type=float, default=0.26,
                   help="graph-cut smoothness lambda (default 0.26)")
    p.add_argument("--rays", type=int, default=25, help="rays per face (default 25)")
    p.add_argument("--cone-angle", type=float, default=120.0,
                   help="cone opening angle in degrees (default 120 = 2/3 pi)")
    p.add_argument("--cgal-compatible", action="store_true",
                   help="follow CGAL step by step instead of the area/length-weighted default")
    add_units_option(p, help="units of MESH")
    add_json_option(p, help="write the per-face result as JSON")
