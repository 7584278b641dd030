"""The ``partgrasp`` command line.

A thin layer: argument parsing, progress bars and messages live here, the work
is done by :mod:`server.pipeline` (store + core) and :mod:`planner`. Heavy
modules are imported inside the command functions so that ``partgrasp --help``
answers at once.

Every command exits 0 on success, 2 on bad input (with a one-line message on
stderr, and nothing stored) and 1 on an unexpected failure.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

log = logging.getLogger("partgrasp")


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


# -- helpers ------------------------------------------------------------------


def _parse_counts(items: Sequence[str] | None) -> dict[str, int] | None:
    """Parse ``CATEGORY=N`` items into a dict, checking names and numbers."""
    if not items:
        return None
    from planner import categories

    counts: dict[str, int] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--count takes CATEGORY=N, got {item!r}")
        if name not in categories.CATEGORIES:
            known = ", ".join(categories.CATEGORIES)
            raise UsageError(f"--count: unknown category {name!r} (known: {known})")
        try:
            n = int(value)
        except ValueError:
            raise UsageError(f"--count {item!r}: N must be a whole number") from None
        if not 0 <= n <= 10_000:
            raise UsageError(f"--count {item!r}: N must be between 0 and 10000")
        counts[name] = n
    return counts


def _progress_bar(total: int, desc: str) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A tqdm bar on stderr driven by ``progress(done, total)`` callbacks."""
    from tqdm import tqdm

    # disable=None: a bar on a terminal, nothing in logs and pipes
    bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=None)

    def update(done: int, total_now: int) -> None:
        bar.total = total_now
        bar.n = done
        bar.refresh()

    return update, bar.close


def _open_store(args: argparse.Namespace):
    from db.store import open_store

    return open_store(args.home)


def _write_json(path: str, payload: dict) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=None, separators=(",", ":")))


# -- dataset ------------------------------------------------------------------


def cmd_dataset_generate(args: argparse.Namespace) -> int:
    from planner import dataset

    given = _parse_counts(args.count) or {}
    if args.only and not given:
        raise UsageError("--only needs at least one --count CATEGORY=N")
    counts = given if args.only else {**dataset.default_counts(), **given}
    total = sum(counts.values())
    update, close = _progress_bar(total, "generating")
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

        with _open_store(args) as store:
            added, skipped = pipeline.store_generated(store, objects)
        print(f"stored {added} objects in {store.path} ({skipped} already there)")
    return 0


def _categories():
    from planner import categories

    return categories.CATEGORIES


# -- import -------------------------------------------------------------------


def cmd_import(args: argparse.Namespace) -> int:
    from planner import mesh_io
    from server import pipeline

    if args.category not in _categories():
        known = ", ".join(_categories())
        raise UsageError(f"unknown category {args.category!r} (known: {known})")
    limits = mesh_io.ImportLimits(max_faces=args.max_faces)
    mesh = mesh_io.load_mesh(
        args.mesh,
        units=args.units,
        limits=limits,
        keep_largest=args.largest_body,
        require_watertight=args.require_watertight,
    )
    name = args.name or Path(args.mesh).stem
    with _open_store(args) as store:
        object_id = pipeline.store_imported(store, mesh, name=name, category=args.category)
    for line in mesh.report:
        print(f"  {line}")
    print(
        f"imported {name!r} as object {object_id} ({len(mesh.faces)} faces, "
        f"{'watertight' if mesh.watertight else 'NOT watertight'})"
    )
    return 0


# -- db -----------------------------------------------------------------------


def cmd_db_check(args: argparse.Namespace) -> int:
    with _open_store(args) as store:
        problems = store.check()
        path = store.path
    if problems:
        for p in problems:
            print(f"problem: {p}")
        print(f"{path}: {len(problems)} problem(s)")
        return 1
    print(f"{path}: ok (integrity_check, foreign keys and invariants)")
    return 0


def cmd_db_info(args: argparse.Namespace) -> int:
    with _open_store(args) as store:
        print(f"database: {store.path}")
        print(f"schema version: {store.schema_version}")
        for key, value in store.counts().items():
            print(f"{key}: {value}")
    return 0


def cmd_objects_list(args: argparse.Namespace) -> int:
    with _open_store(args) as store:
        rows = store.list_objects(category=args.category)
    if not rows:
        print("no objects (try: partgrasp dataset generate --out DIR --into-db)")
        return 0
    print(f"{'id':>5}  {'name':<24} {'category':<13} {'faces':>7}  status")
    for r in rows:
        print(f"{r.id:>5}  {r.name:<24} {r.category:<13} {r.n_faces:>7}  {r.status}")
    return 0


# -- segmentation -------------------------------------------------------------


def _segmentation_params(args: argparse.Namespace):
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
    params = _segmentation_params(args)
    if (args.mesh is None) == (args.object is None):
        raise UsageError("give either MESH or --object ID")
    if args.mesh is not None:
        if not args.json:
            raise UsageError("segmenting a mesh file needs --json OUT")
        from planner import mesh_io
        from planner.segmentation import segment_mesh

        mesh = mesh_io.read_mesh(args.mesh, units=args.units)
        seg = segment_mesh(mesh.vertices, mesh.faces, params)
        _write_json(args.json, seg.to_json_dict())
        print(
            f"{len(mesh.faces)} faces -> {seg.n_segments} segments in "
            f"{seg.time_s['total']:.2f} s; wrote {args.json}"
        )
        return 0

    from server import pipeline

    with _open_store(args) as store:
        obj = pipeline.resolve_object(store, args.object)
        result = pipeline.segment_object(store, obj.id, params)
    if args.json:
        _write_json(args.json, result.segmentation.to_json_dict())
    named = {k: v for k, v in result.part_of_segment.items() if v is not None}
    print(
        f"object {obj.id} ({obj.name}): {result.segmentation.n_segments} segments, "
        f"{len(named)} mapped to parts, stored as segmentation {result.segmentation_id}"
    )
    for seg_id, part in sorted(result.part_of_segment.items()):
        print(f"  segment {seg_id}: {part or '(for the tutor)'}")
    return 0


# -- hands, planning, quality -------------------------------------------------


def cmd_hands_list(args: argparse.Namespace) -> int:
    from server import pipeline

    with _open_store(args) as store:
        hands = pipeline.list_hands(store)
    for h in hands:
        print(f"{h.name:<16} {h.n_fingers} fingers, {h.n_joints} joints  {h.urdf}")
    return 0


def cmd_hands_add(args: argparse.Namespace) -> int:
    from server import pipeline

    with _open_store(args) as store:
        hand = pipeline.add_hand(store, Path(args.urdf), Path(args.descriptor))
    print(f"registered hand {hand.name!r} ({hand.n_fingers} fingers)")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from server import pipeline

    if not 1 <= args.grasps <= 10_000:
        raise UsageError("--grasps must be between 1 and 10000")
    with _open_store(args) as store:
        obj = pipeline.resolve_object(store, args.object)
        update, close = _progress_bar(args.grasps, f"planning {obj.name}/{args.part}")
        try:
            report = pipeline.plan_part(
                store, obj.id, args.part, args.hand, n_grasps=args.grasps, seed=args.seed,
                progress=update,
            )
        finally:
            close()
    if args.json:
        _write_json(args.json, report)
    stats = report["stats"]
    print(
        f"{len(report['grasps'])} stable grasps from {stats['candidates']} candidates "
        f"({stats['success_rate']:.0%}) on {obj.name}/{args.part} with {args.hand}"
    )
    for g in report["grasps"][:10]:
        print(f"  grasp {g['id']}: epsilon {g['epsilon']:.4f}  contacts {g['n_contacts']}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from server import pipeline

    with _open_store(args) as store:
        path = pipeline.render_grasp(
            store, pipeline.resolve_object(store, args.object).id, args.grasp, Path(args.png),
            width=args.width, height=args.height,
        )
    print(f"wrote {path}")
    return 0


def cmd_quality(args: argparse.Namespace) -> int:
    from planner import quality

    try:
        data = json.loads(Path(args.contacts).read_text())
    except FileNotFoundError:
        raise UsageError(f"no such file: {args.contacts}") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{args.contacts} is not valid JSON: {exc}") from None
    q = quality.quality_from_json(data, mu=args.mu, edges=args.edges)
    print(json.dumps({"epsilon": q.epsilon, "force_closure": q.force_closure,
                      "n_contacts": q.n_contacts, "volume": q.volume}))
    return 0


# -- demo ---------------------------------------------------------------------


def cmd_demo(args: argparse.Namespace) -> int:
    from server import pipeline

    if not 1 <= args.grasps <= 100:
        raise UsageError("--grasps must be between 1 and 100")
    with _open_store(args) as store:
        print(f"store: {store.path}")
        summary = pipeline.run_demo(
            store, hand=args.hand, grasps_per_part=args.grasps, progress=_progress_bar,
            say=print,
        )
    print(f"{'category':<13} {'objects':>7} {'segmented':>9} {'segments':>8} {'parts':>5} "
          f"{'grasps':>6} {'templates':>9}")
    for name, row in summary.items():
        print(f"{name:<13} {row['objects']:>7} {row['segmented']:>9} {row['segments']:>8} "
              f"{row['parts']:>5} {row['grasps']:>6} {row['templates']:>9}")
    if args.no_serve:
        return 0
    print("the REST API needs a key: partgrasp keys create --role robot (or tutor, admin)")
    return cmd_serve(args)


def cmd_demo_robot(args: argparse.Namespace) -> int:
    import time

    from planner import categories
    from server import online, pipeline

    if not 1 <= args.trials <= 1000:
        raise UsageError("--trials must be between 1 and 1000")
    for c in args.category:
        categories.get(c)
    viewer = None
    if args.gui_port is not None:
        import viser

        viewer = viser.ViserServer(port=args.gui_port)
        viewer.initial_camera.position = (1.0, 0.45, 0.45)  # behind the depth camera
        viewer.initial_camera.look_at = (0.55, 0.0, 0.03)  # the table's object region
        print(f"trials are shown at http://localhost:{viewer.get_port()}")
    results = []
    with _open_store(args) as store:
        hand = pipeline.load_hand(store, "panda")
        seed = online.novel_seed(store) if args.seed is None else args.seed
        used = {o.params.get("dataset_seed") for o in store.list_objects()
                if isinstance(o.params, dict)}
        if seed in used:
            raise UsageError(f"--seed {seed} is the seed of stored (training) objects")
        print(f"novel objects: data-set seed {seed} (training objects use {sorted(used)})")
        for cat in args.category:
            n = online.ensure_templates(store, cat, "panda", per_part=args.per_part, say=print)
            print(f"{cat}: {n} templates")

            def show(scene, cap, res):
                if viewer is not None:
                    online.show_trial(viewer, cap, res, hand=hand)

            for i in range(args.trials):
                r = online.run_trial(store, cat, i, dataset_seed=seed, task=args.task,
                                     on_result=show)
                results.append(r)
                err = ("" if r.frame_error is None
                       else f", part frame off {100 * r.frame_error:.1f} cm")
                print(f"  {cat} #{i:<3} {r.outcome:<18} {r.message}"
                      + (f" (part {r.part}, rank {r.rank}{err})" if r.part else ""))
    summary = online.summarize_trials(results)
    print(f"{'category':<13} {'trials':>6} {'success':>8} {'rate':>6} {'percept.':>8} "
          f"{'matching':>8} {'no tmpl':>7} {'no feas.':>8} {'slipped':>7}")
    for cat, row in summary.items():
        print(f"{cat:<13} {row['trials']:>6} {row['success']:>8} {row['success_rate']:>6.0%} "
              f"{row['perception']:>8} {row['matching']:>8} {row['no_templates']:>7} "
              f"{row['no_feasible_grasp']:>8} {row['slipped']:>7}")
    if args.json:
        _write_json(args.json, {"seed": seed, "summary": summary, "trials": [
            {"category": r.category, "index": r.index, "outcome": r.outcome,
             "message": r.message, "part": r.part, "rank": r.rank, "lift": r.lift,
             "frame_error": r.frame_error, "seconds": r.seconds} for r in results]})
    if viewer is not None:
        print("serving the last trial; Ctrl-C to stop")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


# -- serving and API keys -----------------------------------------------------


def _server_settings(args: argparse.Namespace):
    from server.settings import Settings

    for flag, port in (("--api-port", args.api_port), ("--ui-port", args.ui_port)):
        if not 0 <= port <= 65535:
            raise UsageError(f"{flag} must be between 0 and 65535 (0 = any free port)")
    overrides = {"host": args.host, "api_port": args.api_port, "ui_port": args.ui_port}
    if args.home is not None:
        overrides["home"] = Path(args.home)
    return Settings(**overrides)


def cmd_serve(args: argparse.Namespace) -> int:
    from server import serve

    settings = _server_settings(args)
    logging.getLogger("server.serve").setLevel(logging.INFO)  # the addresses, always
    serve.serve(settings)
    return 0


def cmd_ui(args: argparse.Namespace) -> int:
    import threading

    from annotator.app import start_annotator
    from db.store import open_store

    with open_store(args.home) as store:  # creates the folder and the schema on first use
        path = store.path
    handle = start_annotator(path, host=args.host, port=args.port)
    print(f"annotator UI at {handle.url} (store {path}); Ctrl-C stops it", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()
    return 0


def cmd_keys_create(args: argparse.Namespace) -> int:
    from server import auth

    with _open_store(args) as store:
        key_id, key = auth.create_key(store, args.role, label=args.label)
    print(key)
    print(f"key {key_id} ({args.role}) made; it is shown only now, store it safely. "
          "Send it in the X-API-Key header.", file=sys.stderr)
    return 0


def cmd_keys_list(args: argparse.Namespace) -> int:
    import datetime

    with _open_store(args) as store:
        rows = store.list_api_keys()
    if not rows:
        print("no API keys (make one: partgrasp keys create --role robot)")
        return 0
    print(f"{'id':>4}  {'role':<6} {'created (UTC)':<19}  {'state':<8} label")
    for r in rows:
        when = datetime.datetime.fromtimestamp(r.created_at, datetime.UTC)
        state = "revoked" if r.revoked else "active"
        print(f"{r.id:>4}  {r.role:<6} {when:%Y-%m-%d %H:%M:%S}  {state:<8} {r.label}")
    return 0


def cmd_keys_revoke(args: argparse.Namespace) -> int:
    with _open_store(args) as store:
        store.revoke_api_key(args.id)
    print(f"revoked key {args.id}")
    return 0


# -- templates, evaluation, weights, jobs -------------------------------------------


def _store_home(args: argparse.Namespace) -> Path:
    from db.store import default_home

    return Path(args.home).expanduser() if args.home else default_home()


def _run_job_cli(args: argparse.Namespace, kind: str, params: dict, desc: str) -> dict | None:
    """Record a job and run it with a progress bar (or in the background); its status."""
    from server import jobs

    home = _store_home(args)
    if getattr(args, "background", False):
        job_id = jobs.start_job(home, kind, params, backend=args.backend)
        print(f"job {job_id} started in the background "
              f"(follow: partgrasp jobs list; stop: partgrasp jobs cancel {job_id})")
        return None
    job_id = jobs.create_job(home, kind, params)
    return _follow_job(args, job_id, desc)


def _follow_job(args: argparse.Namespace, job_id: int, desc: str) -> dict:
    from server import jobs

    update, close = _progress_bar(0, f"{desc} (job {job_id})")
    try:
        settings = jobs.JobSettings(workers=args.workers, backend=args.backend,
                                    ray_address=args.ray_address)
        status = jobs.run_job(_store_home(args), job_id, progress=update, settings=settings)
    except KeyboardInterrupt:
        close()
        print(f"interrupted; resume with: partgrasp jobs resume {job_id}", file=sys.stderr)
        raise SystemExit(130) from None
    finally:
        close()
    if status["status"] != "done":
        print(f"job {job_id} {status['status']}" + (f": {status['error']}"
                                                     if status["error"] else ""))
    return status


def cmd_templates_build(args: argparse.Namespace) -> int:
    params = {"category": args.category, "hand": args.hand, "per_part": args.per_part,
              "optimize": args.optimize, "seed": args.seed, "labels": args.labels}
    status = _run_job_cli(args, "templates_build", params, f"templates {args.category}")
    if status is None or status["status"] != "done":
        return 0 if status is None else 1
    r = status["result"]
    w = ", ".join(f"{x:+.3f}" for x in r["weights"])
    print(f"stored {r['templates']} templates of {args.category} with {args.hand} "
          f"(weights w = [{w}], optimised: {r['optimised']})")
    for part, n in r["per_part"].items():
        best = r["best_T"][part]
        print(f"  {part:<14} {n:>4} templates from {r['instances'][part]} instances, best T "
              + ("n/a" if best is None else f"{best:.3f}"))
    return 0


def cmd_templates_list(args: argparse.Namespace) -> int:
    with _open_store(args) as store:
        rows = store.query_templates(category=args.category, part=args.part, hand=args.hand,
                                     task=args.task, limit=args.limit)
    print(f"{'id':>6} {'part':<14} {'hand':<12} {'T':>7} {'sc':>5} {'q0':>5} {'q1':>7} "
          f"{'q2':>5} opt")
    for t in rows:
        print(f"{t.id:>6} {t.part_name:<14} {t.hand:<12} {t.transferability:>7.3f} {t.sc:>5.2f} "
              f"{t.q0:>5.2f} {t.q1:>7.4f} {t.q2:>5.2f} {'yes' if t.optimised else 'no'}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    params = {"category": args.category, "hand": args.hand, "seed": args.seed,
              "labels": args.labels, "grasps_per_instance": args.grasps_per_instance,
              "physics": args.physics}
    status = _run_job_cli(args, "evaluate", params, f"evaluate {args.category}")
    if status is None or status["status"] != "done":
        return 0 if status is None else 1
    s = status["result"]
    if args.json:
        _write_json(args.json, s)
    if args.report:
        from planner.report import write_report

        page = write_report(s, args.report, title=f"Leave-one-out evaluation: {args.category}",
                            info={"hand": s["hand"], "labels": s["labels"], "seed": s["seed"],
                                  "weights": s["weights"]["w"], "settings": s["settings"]})
        print(f"report: {page}")

    def pct(x):
        return "  n/a" if x is None else f"{100 * x:5.1f}"

    print(f"{'category':<13} {'part':<13} {'inst':>4} {'all %':>6} {'top5 %':>6} "
          f"{'opt5 %':>6} {'rho':>6}")
    for p in s["parts"]:
        rho = p.get("spearman_T_success")
        print(f"{p['category']:<13} {p['part']:<13} {p['instances']:>4} "
              f"{pct(p.get('success_all')):>6} {pct(p.get('success_top5')):>6} "
              f"{pct(p.get('success_top5_optimised')):>6} "
              f"{'n/a' if rho is None else f'{rho:.3f}':>6}")
        if "physics_all" in p:
            print(f"{'':<13} {'  physics':<13} {'':>4} {pct(p['physics_all']):>6} "
                  f"{pct(p['physics_top5']):>6} {pct(p['physics_top5_optimised']):>6} "
                  f"agree {pct(p['physics_agreement']).strip()}")
    o = s["overall"]
    curve = "  ".join(f"{p}%:{pct(v).strip()}" for p, v in zip(s["percentages"], o["curve"],
                                                                 strict=False))
    print(f"top-p% curve (all): {curve}")
    rho = o.get("spearman_T_success")
    print(f"Spearman(T, success) overall: {'n/a' if rho is None else f'{rho:.3f}'}; "
          f"weights {s['weights']['source']} w = {s['weights']['w']}")
    return 0


def cmd_weights_fit(args: argparse.Namespace) -> int:
    params = {"category": args.category, "hand": args.hand, "seed": args.seed,
              "labels": args.labels, "grasps_per_instance": args.grasps_per_instance}
    status = _run_job_cli(args, "weights_fit", params, "weights fit")
    if status is None or status["status"] != "done":
        return 0 if status is None else 1
    r = status["result"]
    print(f"weights {r['weights_id']}: w = [{', '.join(f'{x:+.4f}' for x in r['w'])}] "
          f"(intercept {r['intercept']:+.4f}), R^2 {r['r2']:.3f} on {r['n_samples']} grasps; "
          f"corr(q_i, sc) = [{', '.join(f'{x:+.3f}' for x in r['correlations'])}]")
    return 0


def cmd_jobs_list(args: argparse.Namespace) -> int:
    from server import jobs

    print(f"{'id':>4} {'kind':<16} {'status':<10} {'progress':>10}  worker")
    for j in jobs.list_jobs(_store_home(args)):
        prog = f"{j['done']}/{j['total'] if j['total'] is not None else '?'}"
        alive = " (gone: resume it)" if j["status"] == "running" and not j["alive"] else ""
        print(f"{j['id']:>4} {j['kind']:<16} {j['status']:<10} {prog:>10}  "
              f"{j['worker'] or ''}{alive}")
    return 0


def cmd_jobs_cancel(args: argparse.Namespace) -> int:
    from server import jobs

    s = jobs.cancel_job(_store_home(args), args.id)
    print(f"job {s['id']}: {s['status']}" + (" (cancel requested)" if s["status"] == "running"
                                            else ""))
    return 0


def cmd_jobs_resume(args: argparse.Namespace) -> int:
    from server import jobs

    if args.background:
        jobs.spawn(_store_home(args), args.id, backend=args.backend)
        print(f"job {args.id} resumed in the background")
        return 0
    s = _follow_job(args, args.id, "resume")
    print(f"job {s['id']}: {s['status']}")
    return 0 if s["status"] == "done" else 1


# -- parser -------------------------------------------------------------------


def _add_serve_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    p.add_argument("--api-port", type=int, default=8000, help="REST API port (default 8000)")
    p.add_argument("--ui-port", type=int, default=8080, help="labelling UI port (default 8080)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="partgrasp",
        description=(
            "Part-based grasp planning for familiar objects (after Vahrenkamp et al., "
            "Humanoids 2016). Data lives in $PARTGRASP_HOME (default "
            "~/.local/share/partgrasp)."
        ),
    )
    parser.add_argument(
        "--home", metavar="DIR", default=None,
        help="data folder (overrides $PARTGRASP_HOME; default ~/.local/share/partgrasp)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    # demo
    p = sub.add_parser(
        "demo", help="run the whole offline pipeline on the generated data set",
        description=(
            "Generate the data set into the store if it is empty, segment every object and "
            "label its parts with the category defaults, and plan grasps for every part."
        ),
    )
    p.add_argument("--hand", default="panda", help="hand to plan with (default: panda)")
    p.add_argument("--grasps", type=int, default=5, help="stable grasps per part (default 5)")
    _add_serve_options(p)
    p.add_argument("--no-serve", action="store_true",
                   help="run the offline steps only, do not start the servers")
    p.set_defaults(func=cmd_demo)
    dsub = p.add_subparsers(dest="demo_action", metavar="ACTION", required=False)
    c = dsub.add_parser(
        "robot", help="simulated robot: pick novel objects from a noisy depth cloud",
        description=(
            "The online phase in pybullet: a novel object of the category (generated with a "
            "data-set seed no stored object has) is dropped on a table, a depth camera gives a "
            "noisy partial cloud, perception and part matching find its parts, the templates "
            "of the wanted parts are checked in order of T for Panda IK and collisions, and the "
            "arm executes the first feasible one: pre-grasp, approach, close, 15 cm lift. A "
            "trial succeeds if the object is still held 2 s after the lift. Builds the "
            "category's templates first if the store has none."
        ),
    )
    c.add_argument("--category", action="append", required=True, metavar="CATEGORY",
                   help="category to test (repeatable)")
    c.add_argument("--trials", type=int, default=20, help="novel objects per category (20)")
    c.add_argument("--task", default=None, help="task that selects the parts (default: any)")
    c.add_argument("--seed", type=int, default=None,
                   help="data-set seed of the novel objects (default: one not in the store)")
    c.add_argument("--per-part", type=int, default=30,
                   help="template candidates per part if templates must be built (30)")
    c.add_argument("--gui-port", type=int, default=None, metavar="P",
                   help="show each trial in the browser (viser) on this port")
    c.add_argument("--json", metavar="FILE", default=None, help="write every trial as JSON")
    c.set_defaults(func=cmd_demo_robot)

    # serve
    p = sub.add_parser(
        "serve", help="serve the REST API and the labelling UI",
        description=(
            "Start the REST API (uvicorn; docs at /docs) and the labelling UI (viser) in one "
            "process, log their addresses, and stop cleanly on Ctrl-C. Settings also come from "
            "PARTGRASP_* environment variables (see server/settings.py)."
        ),
    )
    _add_serve_options(p)
    p.set_defaults(func=cmd_serve)

    # ui
    p = sub.add_parser(
        "ui", help="start the browser UI alone (tutors label parts, researchers inspect grasps)",
        description=(
            "Start the viser annotator UI over the store: label and correct parts, compare "
            "instances of a category, inspect grasps, templates and transfer results, see the "
            "evaluation figures and start or cancel jobs. If the port is busy the next free one "
            "is used; the real address is printed."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 = any free)")
    p.set_defaults(func=cmd_ui)

    # keys
    p = sub.add_parser("keys", help="API keys for the REST API (robot, tutor, admin)")
    ksub = p.add_subparsers(dest="keys_command", metavar="ACTION", required=True)
    c = ksub.add_parser(
        "create", help="make a key and print it once (only its hash is stored)",
        description="robot: read and transfer; tutor: also label and start jobs; "
                    "admin: also keys and deletes.")
    c.add_argument("--role", required=True, choices=("robot", "tutor", "admin"))
    c.add_argument("--label", default="", help="a note on who uses the key")
    c.set_defaults(func=cmd_keys_create)
    c = ksub.add_parser("list", help="the keys (ids, roles, labels; never the keys)")
    c.set_defaults(func=cmd_keys_list)
    c = ksub.add_parser("revoke", help="revoke a key by id")
    c.add_argument("id", type=int, metavar="ID")
    c.set_defaults(func=cmd_keys_revoke)

    # dataset
    p = sub.add_parser("dataset", help="generate the familiar-object data set")
    dsub = p.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    g = dsub.add_parser(
        "generate", help="write meshes with per-face ground-truth parts and a manifest",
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
    g.set_defaults(func=cmd_dataset_generate)

    # import
    p = sub.add_parser(
        "import", help="import a user's mesh (OBJ, STL, PLY, OFF, GLB) into the store",
        description=(
            "Validate and repair a mesh (duplicate vertices, degenerate faces, winding, small "
            "holes), report what was done and store it. Unusable files are refused with a "
            "one-line error and nothing is stored."
        ),
    )
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("--category", required=True, help="category the object belongs to")
    p.add_argument("--name", help="object name (default: the file name)")
    p.add_argument("--units", choices=("mm", "cm", "m"), default="m", help="units of the file")
    p.add_argument("--largest-body", action="store_true",
                   help="keep the largest body of a mesh with several disconnected bodies")
    p.add_argument("--max-faces", type=int, default=500_000, help="face limit (default 500000)")
    p.add_argument("--require-watertight", action="store_true",
                   help="refuse meshes that stay open after repair")
    p.set_defaults(func=cmd_import)

    # db
    p = sub.add_parser("db", help="inspect and check the SQLite store")
    dbsub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    c = dbsub.add_parser("check", help="PRAGMA integrity_check plus the project's invariants",
                         description="Exit 0 when the store is sound, 1 listing the problems.")
    c.set_defaults(func=cmd_db_check)
    c = dbsub.add_parser("info", help="where the store is, its schema version and row counts")
    c.set_defaults(func=cmd_db_info)

    # objects
    p = sub.add_parser("objects", help="list the objects in the store")
    osub = p.add_subparsers(dest="objects_command", metavar="ACTION", required=True)
    c = osub.add_parser("list", help="objects with their status")
    c.add_argument("--category", help="only this category")
    c.set_defaults(func=cmd_objects_list)

    # segment
    p = sub.add_parser(
        "segment", help="segment a mesh into parts with the Shape Diameter Function",
        description=(
            "SDF segmentation after Shapira et al. 2008 / CGAL. With MESH it writes --json OUT; "
            "with --object ID it stores the segmentation and maps segments to the category's "
            "part names."
        ),
    )
    p.add_argument("mesh", nargs="?", metavar="MESH", help="mesh file to segment")
    p.add_argument("--object", metavar="ID", help="object id or name in the store")
    p.add_argument("--clusters", type=int, default=5, help="Gaussian clusters k (default 5)")
    p.add_argument("--smoothing", type=float, default=0.26,
                   help="graph-cut smoothness lambda (default 0.26)")
    p.add_argument("--rays", type=int, default=25, help="rays per face (default 25)")
    p.add_argument("--cone-angle", type=float, default=120.0,
                   help="cone opening angle in degrees (default 120 = 2/3 pi)")
    p.add_argument("--cgal-compatible", action="store_true",
                   help="follow CGAL step by step instead of the area/length-weighted default")
    p.add_argument("--units", choices=("mm", "cm", "m"), default="m", help="units of MESH")
    p.add_argument("--json", metavar="OUT", help="write the per-face result as JSON")
    p.set_defaults(func=cmd_segment)

    # hands
    p = sub.add_parser("hands", help="list or register robot hands")
    hsub = p.add_subparsers(dest="hands_command", metavar="ACTION", required=True)
    c = hsub.add_parser("list", help="the registered hands")
    c.set_defaults(func=cmd_hands_list)
    c = hsub.add_parser("add", help="register a hand from a URDF and a descriptor JSON")
    c.add_argument("urdf", metavar="URDF")
    c.add_argument("--descriptor", required=True, metavar="FILE", help="hand descriptor JSON")
    c.set_defaults(func=cmd_hands_add)

    # plan
    p = sub.add_parser("plan", help="plan grasps on a labelled part of a stored object")
    p.add_argument("--object", required=True, metavar="ID", help="object id or name")
    p.add_argument("--part", required=True, metavar="NAME", help="part name, e.g. handle")
    p.add_argument("--hand", required=True, metavar="HAND", help="hand name (see hands list)")
    p.add_argument("--grasps", type=int, required=True, metavar="N", help="stable grasps wanted")
    p.add_argument("--seed", type=int, default=0, help="planning seed (default 0)")
    p.add_argument("--json", metavar="OUT", help="write the grasps and statistics as JSON")
    p.set_defaults(func=cmd_plan)

    # render
    p = sub.add_parser("render", help="draw a stored grasp on its object as a PNG")
    p.add_argument("--object", required=True, metavar="ID", help="object id or name")
    p.add_argument("--grasp", required=True, type=int, metavar="ID", help="grasp id")
    p.add_argument("--png", required=True, metavar="OUT", help="output PNG")
    p.add_argument("--width", type=int, default=800)
    p.add_argument("--height", type=int, default=600)
    p.set_defaults(func=cmd_render)

    # quality
    p = sub.add_parser(
        "quality", help="epsilon and force closure of given contacts",
        description=(
            "Ferrari-Canny epsilon (distance from the wrench-space origin to the hull) for "
            "contacts in a JSON file: points, outward normals, center_of_mass, radius."
        ),
    )
    p.add_argument("--contacts", required=True, metavar="FILE.json")
    p.add_argument("--mu", type=float, default=None, help="friction coefficient")
    p.add_argument("--edges", type=int, default=None, help="friction cone edges (default 8)")
    p.set_defaults(func=cmd_quality)

    # templates / evaluate / weights / jobs
    def job_options(q: argparse.ArgumentParser, *, labels: bool = True) -> None:
        q.add_argument("--hand", default="panda", help="hand (default: panda)")
        q.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
        if labels:
            q.add_argument("--labels", choices=("ground-truth", "stored"),
                           default="ground-truth",
                           help="part labels: the generated objects' ground truth (the "
                                "paper's tutor-corrected parts) or the stored segmentation's "
                                "(default: ground-truth)")
        q.add_argument("--workers", type=int, default=2,
                       help="worker processes (default 2; 0 = run in this process)")
        q.add_argument("--background", action="store_true",
                       help="start the job in the background and return its id")
        backend_options(q)

    def backend_options(q: argparse.ArgumentParser) -> None:
        q.add_argument("--backend", choices=("process", "ray"), default="process",
                       help="run the units in a local process pool (default) or as Ray tasks "
                            "(needs the 'ray' extra; same results for the same seed)")
        q.add_argument("--ray-address", default=None, metavar="ADDR",
                       help="Ray cluster to join (default: start a local Ray instance)")

    p = sub.add_parser("templates", help="build and list category template grasps")
    tsub = p.add_subparsers(dest="templates_command", metavar="ACTION", required=True)
    c = tsub.add_parser(
        "build", help="plan, transfer, optimise and store templates for every part of a category",
        description=(
            "For every part of the category: plan grasps on random instances, transfer each "
            "to the other instances, score it by the transferability T and (with --optimize) "
            "move its translation with Subplex to raise T; store the templates. Runs as a "
            "resumable job."),
    )
    c.add_argument("--category", required=True)
    c.add_argument("--per-part", type=int, default=10, help="template candidates per part "
                   "(default 10)")
    c.add_argument("--optimize", action="store_true", help="Subplex on the translation")
    job_options(c)
    c.set_defaults(func=cmd_templates_build)
    c = tsub.add_parser("list", help="stored templates of a category, best T first")
    c.add_argument("--category", required=True)
    c.add_argument("--part", default=None)
    c.add_argument("--hand", default=None)
    c.add_argument("--task", default=None)
    c.add_argument("--limit", type=int, default=20)
    c.set_defaults(func=cmd_templates_list)

    p = sub.add_parser(
        "evaluate", help="leave-one-out evaluation of grasp transfer (paper Fig. 6 and 7)",
        description=(
            "Each object is left out once, templates are built from the others and applied "
            "to it. Reports per category and part the success rate over all templates, over "
            "the 5%% best by T, and over the 5%% best after Subplex; the success rate of the "
            "top p%% by T; and Spearman's rank correlation between T and success."),
    )
    p.add_argument("--category", required=True, help="a category name or 'all'")
    p.add_argument("--json", metavar="OUT", default=None, help="write the numbers as JSON")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="write PNG plots and an HTML page into DIR")
    p.add_argument("--grasps-per-instance", type=int, default=2,
                   help="grasps planned on every instance (default 2)")
    p.add_argument("--physics", action="store_true",
                   help="also execute every collision-free transfer in pybullet's dynamics "
                        "(close with force, lift, shake) and report that success rate beside "
                        "the force-closure one (slow: about 1 s per transfer)")
    job_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("weights", help="the transferability weights of eq. (3)")
    wsub = p.add_subparsers(dest="weights_command", metavar="ACTION", required=True)
    c = wsub.add_parser(
        "fit", help="recompute the weights by a correlation analysis over the data set",
        description=(
            "Plan grasps on every instance of every part, transfer them to the part's other "
            "instances and fit sc ~ w0 q0 + w1 q1 + w2 q2 by least squares; store the weights "
            "with their data and R^2."),
    )
    c.add_argument("--category", default="all", help="a category, or 'all' (default)")
    c.add_argument("--grasps-per-instance", type=int, default=2)
    job_options(c)
    c.set_defaults(func=cmd_weights_fit)

    p = sub.add_parser("jobs", help="list, cancel or resume background jobs")
    jsub = p.add_subparsers(dest="jobs_command", metavar="ACTION", required=True)
    c = jsub.add_parser("list", help="jobs with status and progress")
    c.set_defaults(func=cmd_jobs_list)
    c = jsub.add_parser("cancel", help="ask a job to stop")
    c.add_argument("id", type=int)
    c.set_defaults(func=cmd_jobs_cancel)
    c = jsub.add_parser("resume", help="resume a job whose process died (checkpointed units "
                        "are kept)")
    c.add_argument("id", type=int)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--background", action="store_true")
    backend_options(c)
    c.set_defaults(func=cmd_jobs_resume)

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"partgrasp: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # user-facing errors from the layers below
        if _is_user_error(exc):
            print(f"partgrasp: error: {_message(exc)}", file=sys.stderr)
            return 2
        raise


def _is_user_error(exc: Exception) -> bool:
    from server.pipeline import USER_ERRORS

    return isinstance(exc, USER_ERRORS)


def _message(exc: Exception) -> str:
    # KeyError wraps its message in quotes; the others print as they are.
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


if __name__ == "__main__":
    sys.exit(main())
