"""Annotator speed with the real browser: first render of a 50k-face object, click-to-recolour.

Builds a store with one hammer subdivided to >= 50 000 faces, segmented with its
ground-truth parts, starts the annotator and opens it in headless Chromium:

- first render: from ``page.goto`` until a screenshot shows both part colours
  (target < 3 s);
- click-to-recolour (server side): a real click on the mesh, from the click
  event reaching the handler to the recoloured nodes being queued (ray cast on
  the server + selection + in-place colour update), and the same for labelling
  a segment (store write included), called directly. Target < 100 ms.

Run from the repository root: ``python -m bench.ui`` (about 40 s on 2 cores; ``python
bench/ui.py`` would put ``bench/`` first on ``sys.path``, where ``bench/planner.py``
shadows the ``planner`` package).
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

# Run as a file, bench/ is first on sys.path and bench/planner.py would shadow the
# planner package: drop it (python -m bench.<name> needs nothing).
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def build(path: Path, min_faces: int = 50_000) -> int:
    import trimesh

    from db import Store
    from planner.dataset import generate_object
    from server import pipeline

    obj = generate_object("hammer", 0, 0, resolution=32)
    v, f, part = obj.vertices, obj.faces, obj.face_part
    while len(f) < min_faces:
        v, f = trimesh.remesh.subdivide(v, f)
        part = np.repeat(part, 4)  # face k becomes faces 4k .. 4k + 3
    store = Store(path)
    pipeline.store_generated(store, [])
    oid = store.add_object(name="hammer_50k", category="hammer", vertices=v, faces=f,
                           source="generated", gt_face_part=part, gt_part_names=obj.part_names)
    store.add_segmentation(oid, segment=np.where(part < 0, 0, part), sdf=None, params={},
                           mode="ground_truth",
                           parts=[dict(name=n, segment_ids=[i])
                                  for i, n in enumerate(obj.part_names)])
    store.close()
    return len(f)


def main() -> None:
    """Print the two figures (and the number of faces)."""
    import os

    from annotator.app import start_annotator
    from annotator.browser import Browser, colour_fraction
    from annotator.scene import PART_PALETTE

    path = Path(tempfile.mkdtemp()) / "partgrasp.sqlite"
    n_faces = build(path)
    handle = start_annotator(path, port=0)
    marks: dict[str, float] = {}
    handle.app.listen("client_ready",
                      lambda *a: marks.setdefault("ready", time.perf_counter()))
    try:
        with Browser(handle, width=1000, height=700) as b:
            t0 = time.perf_counter()
            b.page.goto(handle.url)
            while True:
                shot = b.screenshot()
                if all(colour_fraction(shot, PART_PALETTE[i]) > 0.002 for i in (0, 1)):
                    break
                if time.perf_counter() - t0 > 60:
                    raise TimeoutError("the mesh never rendered")
            first_render = time.perf_counter() - t0
            b.views = handle.app.clients[next(iter(handle.app.clients))]
            b.client_id = next(iter(handle.app.clients))
            build_s = b.views.build_s
            b.dismiss_notifications()
            b.settle()
            view = b.views.views["Label"]
            clicked = threading.Event()
            handle.app.listen("label_click", lambda v, f: clicked.set())
            clicks = []
            centres = view.session.mesh().triangles_center
            cam = np.asarray(handle.app.server.get_clients()[b.client_id].camera.position)
            rng = np.random.default_rng(0)
            for face in rng.choice(len(centres), 400, replace=False):
                if view.session.pick_face(cam, centres[face] - cam) != face:
                    continue
                clicked.clear()
                b.click_world(centres[face])
                if clicked.wait(5):
                    clicks.append(view.last_timings["click_to_recolour_s"])
                if len(clicks) == 10:
                    break
            labels = []
            for k in range(10):
                view.select_segment(k % 2)
                t = time.perf_counter()
                view.assign_part(("handle", "head")[k % 2])
                labels.append(time.perf_counter() - t)
    finally:
        handle.stop()
    load = os.getloadavg()[0]
    print(f"object: {n_faces} faces, 2 segments; load average {load:.1f} on "
          f"{os.cpu_count()} cores; software WebGL (SwiftShader), 1000x700 px")
    print(f"page load to views built and scene sent: {marks['ready'] - t0:.2f} s, of which "
          f"the server's share (build views, send the 50k-face scene) {build_s:.2f} s")
    print(f"first render (browser, page load to both part colours on screen): {first_render:.2f} s"
          " (target < 3 s)")
    print(f"click-to-recolour, server side (real clicks, n={len(clicks)}): median "
          f"{1000 * np.median(clicks):.1f} ms, max {1000 * np.max(clicks):.1f} ms "
          "(target < 100 ms)")
    print(f"label a segment + recolour, server side (n={len(labels)}): median "
          f"{1000 * np.median(labels):.1f} ms, max {1000 * np.max(labels):.1f} ms")


if __name__ == "__main__":
    main()
