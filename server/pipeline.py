"""Application services: the pipeline's steps over the store.

Each function here joins one step of the core (:mod:`planner`) to the store
(:mod:`db`): it reads what the step needs, runs it and writes the result in one
transaction. The CLI, the REST API and the annotator UI all call these, so a
step behaves the same whichever door it is started from.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from db import AlreadyExists, NotFound, Store, VersionConflict
from planner import categories
from server.limits import MAX_ID

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


USER_ERRORS: tuple[type[BaseException], ...] = (NotFound, AlreadyExists, VersionConflict,
                                                ValueError, KeyError, FileNotFoundError)
"""Exceptions that mean bad input (shown to the user as one line), not a bug.

``planner.mesh_io.MeshImportError`` is a ``ValueError``, and so are the
validation errors of the core and the store.
"""


# -- objects ------------------------------------------------------------------


def ensure_categories(store: Store) -> None:
    """Store the built-in categories, keeping part names tutors added to a vocabulary.

    ``Store.ensure_categories`` replaces a vocabulary by the one given; with
    the built-in registry alone, names added in the UI would vanish at the
    next start and the parts labelled with them could no longer be saved.
    """
    from dataclasses import replace

    merged = []
    for cat in categories.CATEGORIES.values():
        try:
            stored = store.get_category(cat.name)
        except NotFound:
            merged.append(cat)
            continue
        extra = tuple(p for p in stored.parts if p.name not in cat.part_names)
        merged.append(replace(cat, parts=cat.parts + extra))
    store.ensure_categories(merged)


def store_generated(store: Store, objects: Iterable) -> tuple[int, int]:
    """Store generated objects with their ground-truth parts, in one transaction.

    Objects whose name is already stored are skipped. Returns ``(added, skipped)``.
    """
    ensure_categories(store)
    existing = {o.name for o in store.list_objects()}
    items = []
    skipped = 0
    for obj in objects:
        if obj.name in existing:
            skipped += 1
            continue
        items.append(
            dict(
                name=obj.name, category=obj.category, vertices=obj.vertices, faces=obj.faces,
                source="generated", gt_face_part=obj.face_part, gt_part_names=obj.part_names,
                params={**obj.params, "seed": obj.seed},
            )
        )
    store.add_objects(items)
    return len(items), skipped


def store_imported(store: Store, mesh, *, name: str, category: str) -> int:
    """Store an imported mesh (``planner.mesh_io.ImportedMesh``); return the object id.

    ``name`` follows the API's name rule (``planner.categories.check_name``), as it does
    from every door (``partgrasp import --name``, ``POST /objects``); ``ValueError`` else.
    """
    categories.check_name(name, "object name")
    ensure_categories(store)
    return store.add_object(
        name=name, category=category, vertices=mesh.vertices, faces=mesh.faces,
        source="imported",
        params={"source_format": mesh.source_format, "file_sha256": mesh.sha256,
                "repairs": list(mesh.report), "watertight": mesh.watertight},
    )


def resolve_object(store: Store, ref: str | int):
    """The object with id ``ref`` (digits) or name ``ref``; ``NotFound`` otherwise."""
    text = str(ref)
    if text.isdigit():
        if int(text) > MAX_ID:  # no such id, and too large for SQLite to look up
            raise NotFound(f"no object with id {text[:40]}")
        return store.get_object(int(text))
    return store.find_object(text)


# -- segmentation -------------------------------------------------------------


@dataclass(frozen=True)
class SegmentResult:
    """A stored segmentation and the part each segment was mapped to (None = tutor).

    ``review``: why the naming misses a category part (empty when complete;
    the object is then ``needs_review``).
    """

    segmentation_id: int
    segmentation: object  # planner.segmentation.Segmentation
    part_of_segment: dict[int, str | None]
    review: tuple[str, ...] = ()


def default_parts(category: str, part_of_segment: dict[int, str | None]) -> list[dict]:
    """Part rows for the store: each named part with the category's default labels."""
    cat = categories.get(category)
    by_name: dict[str, list[int]] = {}
    for seg_id, name in sorted(part_of_segment.items()):
        if name is not None:
            by_name.setdefault(name, []).append(int(seg_id))
    rows = []
    for spec in cat.parts:
        if spec.name in by_name:
            rows.append(
                dict(name=spec.name, segment_ids=by_name[spec.name],
                     functional_label=spec.functional_label,
                     grasp_prohibited=spec.grasp_prohibited, tasks=list(spec.tasks))
            )
    return rows


def segment_object(store: Store, object_id: int, params=None) -> SegmentResult:
    """Segment a stored object, split and name its segments by part, store both.

    The SDF segments are split where the category's geometry says
    (:func:`planner.part_naming.name_parts`; not with ``cgal_compatible``,
    whose segments stay CGAL's) and become the object's current
    segmentation; parts that could be named get the category's default
    functional labels, the rest are left for the tutor. A naming that misses
    a category part leaves the object ``needs_review``.
    """
    from planner.part_naming import NamingParams, name_parts
    from planner.segmentation import SegmentationParams, segment_mesh

    params = params or SegmentationParams()
    obj = store.get_object(object_id)
    vertices, faces = store.object_mesh(object_id)
    seg = segment_mesh(vertices, faces, params)
    naming = name_parts(vertices, faces, seg, obj.category,
                        NamingParams(split=not params.cgal_compatible))
    seg = naming.apply(seg)
    seg_id = store.add_segmentation(
        object_id, segment=seg.segment, sdf=seg.sdf, params=params,
        mode="cgal_compatible" if params.cgal_compatible else "sdf_weighted",
        parts=default_parts(obj.category, naming.part_of_segment),
    )
    if naming.review:
        log.info("object %d (%s) needs review: %s", obj.id, obj.name, "; ".join(naming.review))
    return SegmentResult(seg_id, seg, naming.part_of_segment, naming.review)


def segment_ground_truth(store: Store, object_id: int, params=None) -> int:
    """Store a generated object's ground-truth parts as its current segmentation.

    The per-face SDF is computed as in the SDF segmentation (raw cone rays,
    filled and smoothed), so the planner's grasp centre is placed the same
    way; segment ``i`` is ground-truth part ``i``. This is the tutor-corrected
    labelling that the paper's evaluation assumes. Returns the segmentation id.
    """
    from planner import sdf as sdf_mod
    from planner.segmentation import SegmentationParams

    params = params or SegmentationParams()
    obj = store.get_object(object_id)
    if obj.gt_face_part is None or obj.gt_part_names is None:
        raise ValueError(f"object {obj.id} ({obj.name}) has no ground-truth parts "
                         "(only generated objects do)")
    vertices, faces = store.object_mesh(object_id)
    raw = sdf_mod.compute_sdf(vertices, faces, rays=params.rays, cone_angle=params.cone_angle)
    smooth, _ = sdf_mod.postprocess_sdf(raw, sdf_mod.face_adjacency(faces))
    gt = np.asarray(obj.gt_face_part, dtype=np.int64)
    if (gt < 0).any():
        raise ValueError(f"object {obj.id} has faces without a ground-truth part")
    mapping = {i: name for i, name in enumerate(obj.gt_part_names)}
    return store.add_segmentation(
        object_id, segment=gt, sdf=smooth, params=params, mode="ground_truth",
        parts=default_parts(obj.category, mapping),
    )


def part_faces(store: Store, object_id: int, part: str) -> tuple[np.ndarray, object, object]:
    """Face indices of a labelled part of an object's current segmentation.

    Returns ``(faces (k,) int64, SegmentationRow, PartRow)``; ``NotFound``
    when the object is not segmented or has no part of that name.
    """
    seg = store.current_segmentation(object_id)
    if seg is None:
        raise NotFound(f"object {object_id} is not segmented (run: partgrasp segment --object "
                       f"{object_id})")
    for row in store.list_parts(seg.id):
        if row.name == part:
            idx = np.flatnonzero(np.isin(seg.face_segment, row.segment_ids))
            return idx, seg, row
    names = ", ".join(r.name for r in store.list_parts(seg.id)) or "none labelled"
    raise NotFound(f"object {object_id} has no part {part!r} (parts: {names})")


# -- hands --------------------------------------------------------------------


@dataclass(frozen=True)
class HandInfo:
    """What ``partgrasp hands list`` shows of a registered hand."""

    name: str
    urdf: str
    n_fingers: int
    n_joints: int
    builtin: bool


def ensure_hands(store: Store) -> None:
    """Register the built-in hands (their descriptors ship with ``planner``)."""
    from planner import hands

    known = {h.name for h in store.list_hands()}
    for name, path in hands.BUILTIN_HANDS.items():
        if name not in known:
            hand = hands.get_hand(name)
            store.add_hand(name, urdf_path=str(hand.urdf), descriptor={"builtin": True,
                           "descriptor_file": str(path)})


def load_hand(store: Store, name: str):
    """The ``planner.hands.HandDescriptor`` of a registered hand; ``NotFound`` otherwise."""
    from pathlib import Path

    from planner import hands

    ensure_hands(store)
    row = store.get_hand(name)
    if name in hands.BUILTIN_HANDS:
        # Built-ins load from the installed package, so a moved checkout still works.
        return hands.get_hand(name)
    urdf = Path(row.urdf_path)
    return hands.hand_from_dict(dict(row.descriptor), base_dir=urdf.parent, urdf=urdf)


def list_hands(store: Store) -> list[HandInfo]:
    """The registered hands, built-in ones included."""
    from planner import hands

    ensure_hands(store)
    out = []
    for row in store.list_hands():
        h = load_hand(store, row.name)
        out.append(HandInfo(row.name, str(h.urdf), len(h.fingers), len(h.joints),
                            row.name in hands.BUILTIN_HANDS))
    return out


def add_hand(store: Store, urdf, descriptor) -> HandInfo:
    """Validate a user's hand (URDF + descriptor JSON) and register it.

    The descriptor is loaded with the given URDF, so a bad file is refused
    before anything is stored.
    """
    import json
    from pathlib import Path

    from planner import hands

    urdf, descriptor = Path(urdf).resolve(), Path(descriptor).resolve()
    if not urdf.is_file():
        raise FileNotFoundError(f"no such URDF: {urdf}")
    hand = hands.load_hand(descriptor, urdf=urdf)
    categories.check_name(hand.name, "hand name")  # the API's rule, before it is stored
    if hand.name in hands.BUILTIN_HANDS:
        raise ValueError(f"{hand.name!r} is a built-in hand; give yours another name")
    data = json.loads(descriptor.read_text())
    store.add_hand(hand.name, urdf_path=str(urdf), descriptor=data)
    return HandInfo(hand.name, str(urdf), len(hand.fingers), len(hand.joints), False)


# -- planning -----------------------------------------------------------------


def cache_dir(store: Store):
    """``$PARTGRASP_HOME/cache``: derived data (collision decompositions) kept across runs."""
    path = store.path.parent / "cache"
    path.mkdir(exist_ok=True)
    return path


def plan_part(store: Store, object_id: int, part: str, hand_name: str, *, n_grasps: int,
              seed: int = 0, max_candidates: int | None = None,
              progress: Progress | None = None) -> dict:
    """Plan grasps on a labelled part of a stored object and store the stable ones.

    Returns a JSON-able report: the stored grasps (id, epsilon, contacts,
    ``T_part_tcp``) and the planner's statistics.
    """
    from planner.grasp_planner import part_frame, plan_grasps

    obj = store.get_object(object_id)
    hand = load_hand(store, hand_name)
    idx, seg, part_row = part_faces(store, object_id, part)
    vertices, faces = store.object_mesh(object_id)
    found = [0]

    def on_candidate(done: int, grasps: int) -> None:
        found[0] = grasps
        if progress is not None:
            progress(grasps, n_grasps)

    result = plan_grasps(
        vertices, faces, idx, seg.face_sdf, hand, n_grasps=n_grasps, seed=seed,
        max_candidates=max_candidates, grasp_prohibited=part_row.grasp_prohibited, part=part,
        progress=on_candidate, cache_dir=cache_dir(store),
    )
    T_obj_part = part_frame(vertices, faces, idx)
    T_part_obj = np.linalg.inv(T_obj_part)
    rows = []
    for g in result.grasps:
        c = g.contacts.transformed(T_part_obj)  # the store keeps contacts in the part frame
        rows.append(dict(
            object_id=obj.id, segmentation_id=seg.id, part_name=part, hand=hand.name,
            T_part_tcp=g.T_part_tcp, T_object_part=T_obj_part, joints=g.joints,
            contact_points=c.points, contact_normals=c.normals, epsilon=g.epsilon,
            force_closure=g.force_closure, seed=seed,
        ))
    ids = store.add_grasps(rows)
    s = result.stats
    return {
        "object": obj.id, "object_name": obj.name, "part": part, "hand": hand.name,
        "seed": seed,
        "grasps": [
            {"id": gid, "epsilon": g.epsilon, "force_closure": g.force_closure,
             "n_contacts": len(g.contacts), "fingers": g.fingers,
             "T_part_tcp": np.asarray(g.T_part_tcp).tolist(),
             "joints": np.asarray(g.joints).tolist(), "candidate": g.candidate}
            for gid, g in zip(ids, result.grasps, strict=True)
        ],
        "stats": {"candidates": s.candidates, "grasps": s.grasps,
                  "success_rate": s.grasps / s.candidates if s.candidates else 0.0,
                  "rejections": dict(s.rejections), "queries": s.queries,
                  "seconds": s.seconds},
    }


# -- the demo's offline part --------------------------------------------------


ProgressFactory = Callable[[int, str], tuple[Progress, Callable[[], None]]]
"""``factory(total, description) -> (update(done, total), close())``: a progress bar."""


def _no_progress(total: int, desc: str) -> tuple[Progress, Callable[[], None]]:
    return (lambda done, total: None), (lambda: None)


def _segment_worker(store_path: str, object_id: int,
                    sdf_workers: int | None = None) -> tuple[int, int, int]:
    from db import Store
    from planner.segmentation import SegmentationParams

    with Store(store_path) as store:
        r = segment_object(store, object_id, SegmentationParams(workers=sdf_workers))
        named = sum(1 for v in r.part_of_segment.values() if v is not None)
        return object_id, r.segmentation.n_segments, named


def _plan_worker(store_path: str, object_id: int, part: str, hand: str, n: int,
                 seed: int) -> tuple[int, str, int, int]:
    from db import Store

    with Store(store_path) as store:
        r = plan_part(store, object_id, part, hand, n_grasps=n, seed=seed,
                      max_candidates=20 * n)
        return object_id, part, r["stats"]["grasps"], r["stats"]["candidates"]


def _run_parallel(fn, jobs: list[tuple], workers: int, progress: Progress) -> list:
    """Run ``fn(*job)`` for every job on ``workers`` processes (1 = in this process)."""
    results = []
    if workers <= 1:
        for i, job in enumerate(jobs):
            results.append(fn(*job))
            progress(i + 1, len(jobs))
        return results
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: pybullet and Embree do not survive fork cleanly
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(fn, *job) for job in jobs]
        for i, fut in enumerate(as_completed(futures)):
            results.append(fut.result())
            progress(i + 1, len(jobs))
    return results


def run_demo(store: Store, *, hand: str = "panda", grasps_per_part: int = 5,
             templates_per_part: int = 10, seed: int = 0,
             weight_grasps_per_instance: int | None = None,
             workers: int | None = None, progress: ProgressFactory = _no_progress,
             say: Callable[[str], None] = log.info) -> dict:
    """The offline pipeline on the embedded default, picking up where it left off.

    Generates the default data set into the store if it holds no objects,
    registers the built-in hands, segments every unsegmented object (mapping
    segments to the category's parts with default labels) and plans
    ``grasps_per_part`` grasps with ``hand`` on every labelled part that has
    none yet, fits global transferability weights if none are stored
    (``weight_grasps_per_instance`` grasps per instance, default
    :data:`WEIGHT_GRASPS_PER_INSTANCE`), and builds ``templates_per_part``
    templates per part for every category without templates of ``hand``.
    Returns a summary per category.
    """
    import os

    from planner import dataset

    workers = workers or min(2, os.cpu_count() or 1)
    ensure_categories(store)
    ensure_hands(store)
    load_hand(store, hand)  # fail early on an unknown hand
    if not store.list_objects():
        counts = dataset.default_counts()
        update, close = progress(sum(counts.values()), "generating")
        try:
            objects = dataset.generate_dataset(counts, seed=seed, progress=update)
        finally:
            close()
        added, _ = store_generated(store, objects)
        say(f"generated and stored {added} objects")

    todo = [o.id for o in store.list_objects() if o.status == "unsegmented"]
    if todo:
        update, close = progress(len(todo), "segmenting")
        try:
            # objects in parallel: each one's rays need no second process then
            sdf_workers = 1 if workers > 1 else None
            jobs = [(str(store.path), i, sdf_workers) for i in todo]
            _run_parallel(_segment_worker, jobs, workers, update)
        finally:
            close()
        say(f"segmented {len(todo)} objects")

    planned = {(g.object_id, g.part_name) for g in store.list_grasps(hand=hand)}
    jobs = []
    for obj in store.list_objects():
        seg = store.current_segmentation(obj.id)
        if seg is None:
            continue
        for part in store.list_parts(seg.id):
            if not part.grasp_prohibited and (obj.id, part.name) not in planned:
                jobs.append((str(store.path), obj.id, part.name, hand, grasps_per_part, seed))
    if jobs:
        update, close = progress(len(jobs), f"planning ({hand})")
        try:
            _run_parallel(_plan_worker, jobs, workers, update)
        finally:
            close()
        say(f"planned grasps on {len(jobs)} parts")
    ensure_global_weights(store, hand=hand, seed=seed, progress=progress, say=say,
                          grasps_per_instance=weight_grasps_per_instance
                          or WEIGHT_GRASPS_PER_INSTANCE)
    build_missing_templates(store, hand=hand, per_part=templates_per_part, seed=seed,
                            progress=progress, say=say)
    return demo_summary(store, hand)


def labelled_instances(store: Store, category: str) -> dict[str, int]:
    """How many objects of a category have each part labelled (current segmentations)."""
    counts: dict[str, int] = {}
    for obj in store.list_objects(category=category):
        seg = store.current_segmentation(obj.id)
        for row in store.list_parts(seg.id) if seg is not None else ():
            counts[row.name] = counts.get(row.name, 0) + 1
    return counts


WEIGHT_GRASPS_PER_INSTANCE = 3
"""Grasps the demo's weights fit plans on every labelled instance of every part.

The paper fitted its weights on more than 100 objects; the default data set
has 68, so one grasp per instance gave 125 grasps, and the fit's bootstrap
intervals were wide. Three give about 370 grasps and 5,000 transfers."""


def ensure_global_weights(store: Store, *, hand: str, seed: int = 0,
                          grasps_per_instance: int = WEIGHT_GRASPS_PER_INSTANCE,
                          progress: ProgressFactory = _no_progress,
                          say: Callable[[str], None] = log.info) -> None:
    """Fit and store global transferability weights (eq. 3) if the store has none.

    Template builds without stored weights fit their own on one category's
    candidates, which are too few and too alike for three weights (a category
    whose grasps all transfer well gets w = [0, 0, 1]); one fit over every
    category's parts is what the paper's correlation analysis does. Runs as a
    checkpointed ``weights_fit`` job on the stored labels; skipped with a
    message when the store holds too few labelled instances or the fit is
    refused (:func:`planner.transferability.fit_weights`).
    """
    try:
        store.get_weights(None)
        return
    except NotFound:
        pass
    if not any(max(labelled_instances(store, c).values(), default=0) >= 2
               for c in categories.CATEGORIES):
        say("weights: skipped (no part is labelled on two or more objects)")
        return
    params = {"category": "all", "hand": hand, "seed": seed, "labels": "stored",
              "grasps_per_instance": grasps_per_instance}
    status = _run_resumable_job(store, "weights_fit", params, "weights", progress, say)
    if status is not None and status["status"] == "done":
        r = status["result"]
        ci = ", ".join(f"[{lo:+.3f}, {hi:+.3f}]" for lo, hi in r["interval"])
        say(f"weights: w = {[round(x, 3) for x in r['w']]} "
            f"({100 * r['confidence']:.0f} % intervals {ci}), R^2 {r['r2']:.3f} "
            f"on {r['n_samples']} grasps ({grasps_per_instance} per instance, "
            f"{r['transfers']} transfers)")


def build_missing_templates(store: Store, *, hand: str, per_part: int, seed: int = 0,
                            progress: ProgressFactory = _no_progress,
                            say: Callable[[str], None] = log.info) -> None:
    """Build templates of ``hand`` (stored labels) for every category that has none.

    Each build is a checkpointed job (``server.jobs``): an interrupted demo
    resumes its unfinished build instead of starting another.
    """
    for category in categories.CATEGORIES:
        if (store.query_templates(category=category, hand=hand, limit=1)
                or not store.list_objects(category=category)):
            continue
        if max(labelled_instances(store, category).values(), default=0) < 2:
            say(f"templates {category}: skipped (no part is labelled on two or more objects)")
            continue
        params = {"category": category, "hand": hand, "per_part": per_part, "seed": seed,
                  "labels": "stored"}
        status = _run_resumable_job(store, "templates_build", params, f"templates {category}",
                                    progress, say)
        if status is None:
            continue
        if status["status"] == "done":
            say(f"templates {category}: {status['result']['templates']} stored")
        else:
            say(f"templates {category}: {status['status']} {status.get('error') or ''}")


def _run_resumable_job(store: Store, kind: str, params: dict, label: str,
                       progress: ProgressFactory, say: Callable[[str], None]) -> dict | None:
    """Resume the unfinished ``kind`` job with these parameters, or start one; its status.

    ``None`` (after saying why) when the job cannot start, e.g. too few
    labelled instances.
    """
    from server import jobs

    keys = ("category", "hand")
    pending = [j for j in store.list_jobs(kind=kind)
               if all(j.params.get(k) == params[k] for k in keys)
               and j.status in ("queued", "running")]
    update, close = progress(1, label)
    try:
        job_id = pending[0].id if pending else jobs.create_job(store.path, kind, params)
        return jobs.run_job(store.path, job_id, progress=update)
    except ValueError as exc:
        say(f"{label}: skipped ({exc})")
        return None
    finally:
        close()


def demo_summary(store: Store, hand: str) -> dict:
    """Per category: objects, segments, parts mapped, grasps of ``hand``, templates, and
    ``needs_review``: objects left out of templates and statistics until a tutor names
    their missing part."""
    summary: dict[str, dict] = {}
    grasps = store.list_grasps(hand=hand)
    for obj in store.list_objects():
        row = summary.setdefault(obj.category, {"objects": 0, "segmented": 0, "segments": 0,
                                                "parts": 0, "grasps": 0, "templates": 0,
                                                "needs_review": 0})
        row["objects"] += 1
        row["needs_review"] += obj.status == "needs_review"
        seg = store.current_segmentation(obj.id)
        if seg is not None:
            row["segmented"] += 1
            row["segments"] += seg.n_segments
            row["parts"] += len(store.list_parts(seg.id))
    by_object = {o.id: o.category for o in store.list_objects()}
    for g in grasps:
        summary[by_object[g.object_id]]["grasps"] += 1
    for category, row in summary.items():
        row["templates"] = len(store.query_templates(category=category, hand=hand, limit=100_000))
    return summary


# -- rendering ----------------------------------------------------------------

PART_COLOURS = np.array([[0.85, 0.37, 0.01], [0.12, 0.47, 0.71], [0.20, 0.63, 0.17],
                         [0.58, 0.40, 0.74], [0.89, 0.10, 0.11], [0.65, 0.34, 0.16]])
"""Colour of the k-th part of a category's vocabulary (unlabelled faces are grey)."""


def grasp_from_row(row):
    """A ``planner.grasp_planner.Grasp`` in the object frame from a stored ``GraspRow``."""
    from planner.contacts import Contacts
    from planner.grasp_planner import Grasp

    T_obj_part = row.T_object_part if row.T_object_part is not None else np.eye(4)
    contacts = Contacts(row.contact_points, row.contact_normals).transformed(T_obj_part)
    return Grasp(
        T_part_tcp=row.T_part_tcp, T_obj_tcp=T_obj_part @ row.T_part_tcp, joints=row.joints,
        contacts=contacts, epsilon=row.epsilon, force_closure=row.force_closure,
        seed=row.seed if row.seed is not None else -1, candidate=-1, part=row.part_name,
        hand=row.hand, fingers=0, volume=0.0,
    )


def face_colours(store: Store, object_id: int, segmentation_id: int | None = None) -> np.ndarray:
    """(F, 3) float RGB per face: its part's colour in category order, grey if unlabelled."""
    obj = store.get_object(object_id)
    seg_id = segmentation_id or obj.current_segmentation_id
    colours = np.full((obj.n_faces, 3), 0.7)
    if seg_id is None:
        return colours
    face_part, names = store.face_parts(seg_id)
    vocabulary = categories.get(obj.category).part_names
    for k, name in enumerate(names):
        if name in vocabulary:
            colours[face_part == k] = PART_COLOURS[vocabulary.index(name) % len(PART_COLOURS)]
    return colours


def render_grasp(store: Store, object_id: int, grasp_id: int, path, *, width: int = 800,
                 height: int = 600):
    """Draw a stored grasp (hand, contacts, coloured parts) on its object as a PNG."""
    from planner.render import render_grasp_png

    row = store.get_grasp(grasp_id)
    if row.object_id != object_id:
        raise ValueError(f"grasp {grasp_id} belongs to object {row.object_id}, not {object_id}")
    if not (64 <= width <= 4096 and 64 <= height <= 4096):
        raise ValueError("--width and --height must be between 64 and 4096 pixels")
    vertices, faces = store.object_mesh(object_id)
    return render_grasp_png(
        vertices, faces, load_hand(store, row.hand), grasp_from_row(row), path,
        face_colours=face_colours(store, object_id, row.segmentation_id), size=(width, height),
    )
