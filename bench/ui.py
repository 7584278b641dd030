"""Annotator speed with the real browser: first render of a 50k-face object, click-to-recolour.

Builds a store with one hammer subdivided to >= 50 000 faces, segmented with its
ground-truth parts, and opens the annotator in headless Chromium (software
WebGL, a fresh profile each time, so nothing is cached):

- first render: from ``page.goto`` until a screenshot shows both part colours
  (target < 3 s). Each run is a tutor opening the page: page load, viser's
  client booting, the login form, the key typed and "Log in" pressed (as fast
  as the test browser can), the server building the views and sending the
  object, the browser drawing it; the time from the "Log in" click is printed
  too. The empty-page floor is the same measurement on a bare
  viser server with the annotator's scene settings that sends two 12-face boxes
  in the two part colours: what no change of ours can go below. Runs alternate
  floor / ours, so load drift on a shared machine hits both alike.
  Screenshots are only taken once an in-page probe saw a WebGL frame draw all
  of the object's faces (polling screenshots during the load would steal CPU
  from the page), so "on screen" is the first screenshot that shows the
  colours: an upper bound of what the tutor sees.
- the breakdown of a run, from the same probe (page side) and the app's events
  (server side), in seconds from ``page.goto``.
- click-to-recolour (server side): a real click on the mesh, from the click
  event reaching the handler to the recoloured nodes being queued (ray cast on
  the server + selection + in-place colour update), and the same for labelling
  a segment (store write included), called directly. Target < 100 ms.

Run from the repository root: ``python -m bench.ui [--repeats N]`` (about 70 s on 2
cores with 5 repeats; ``python bench/ui.py`` works too).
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

PAGE_PROBE = r"""
(() => {
  // Epoch seconds of the first time each thing happened in the page.
  const marks = window.__pgMarks = {};
  const mark = (k) => {
    if (!(k in marks)) marks[k] = (performance.timeOrigin + performance.now()) / 1000;
  };
  // viser's websocket lives in a worker; its messages reach the page as worker messages.
  const NativeWorker = window.Worker;
  window.Worker = class extends NativeWorker {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (e) => {
        const d = e.data;
        if (!d) return;
        if (d.type === "connected") mark("connected");
        if (d.type === "message_batch" && d.messages.some((m) => m.type.includes("Mesh")))
          mark("mesh_received");
      });
    }
  };
  // Indices drawn per animation frame: the object is drawn once a frame covers all its
  // faces; a fence after that frame tells when the GPU (SwiftShader) has finished it.
  let drawn = 0, gl = null, fence = null;
  const P = WebGL2RenderingContext.prototype, de = P.drawElements, da = P.drawArrays;
  P.drawElements = function (mode, count, type, offset) {
    drawn += count; gl = this; return de.call(this, mode, count, type, offset);
  };
  P.drawArrays = function (mode, first, count) {
    drawn += count; gl = this; return da.call(this, mode, first, count);
  };
  const poll = () => {
    if (gl.getSyncParameter(fence, gl.SYNC_STATUS) === gl.SIGNALED) mark("mesh_rendered");
    else setTimeout(poll, 2);
  };
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => raf((ts) => {
    drawn = 0;
    cb(ts);
    if (drawn > 0) mark("first_frame");
    if (drawn >= MIN_INDICES && "mesh_received" in marks && fence === null) {
      mark("mesh_drawn");
      fence = gl.fenceSync(gl.SYNC_GPU_COMMANDS_COMPLETE, 0);
      gl.flush();
      setTimeout(poll, 0);
    }
  });
})();
"""
"""Init script of the page: timestamps of websocket up, mesh received, mesh drawn."""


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


def first_render(handle, n_faces: int, colours, server_marks: dict,
                 key: str | None = None) -> dict:
    """One cold page load of ``handle.url``: seconds from ``page.goto`` to each mark.

    ``key``: log in with it (the annotator); None for the bare floor page.

    ``server_marks`` is filled (epoch seconds) by the server while the page
    loads. The result holds the page's marks (``connected``, ``mesh_received``,
    ``mesh_drawn``, ``mesh_rendered``), the server's, ``on_screen`` (the first
    screenshot showing every colour of ``colours``) and ``cpu_s``, the CPU time
    all Chromium processes spent from ``goto`` to that screenshot.
    """
    from annotator.browser import Browser, colour_fraction

    with Browser(handle, width=1000, height=700) as b:
        b.page.add_init_script(PAGE_PROBE.replace("MIN_INDICES", str(3 * n_faces)))
        cpu0 = b.cpu_seconds()
        t0 = time.time()
        if key is None:
            b.page.goto(handle.url)
        else:
            b.connect()
            server_marks["login_click"] = time.time()
            b.login(key)
        b.page.wait_for_function("() => 'mesh_rendered' in window.__pgMarks",
                                 timeout=60_000, polling=50)
        while True:
            shot = b.screenshot()[::2, ::2]
            if all(colour_fraction(shot, c) > 0.002 for c in colours):
                break
            if time.time() - t0 > 60:
                raise TimeoutError("the mesh never showed its part colours")
        out = {"on_screen": time.time() - t0, "cpu_s": b.cpu_seconds() - cpu0}
        page = b.page.evaluate("window.__pgMarks")
    out.update({k: v - t0 for k, v in page.items()})
    out.update({k: v - t0 for k, v in server_marks.items()})
    return out


class Floor:
    """A bare viser server with the annotator's scene settings, sending two small boxes."""

    def __init__(self) -> None:
        import trimesh
        import viser

        from annotator.app import configure_scene
        from annotator.scene import PART_PALETTE

        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        configure_scene(self.server.scene)
        self.marks: dict[str, float] = {}
        box = trimesh.creation.box((0.1, 0.1, 0.1))
        self.n_faces = 2 * len(box.faces)

        def on_connect(client) -> None:
            self.marks["server_connect"] = time.time()
            for i in (0, 1):
                client.scene.add_mesh_simple(f"/box/{i}", box.vertices, box.faces,
                                             color=PART_PALETTE[i], position=(0.0, 0.12 * i, 0.0))
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = (0.4, -0.45, 0.25)
            client.camera.look_at = (0.0, 0.06, 0.0)
            self.marks["scene_sent"] = self.marks["server_done"] = time.time()

        self.server.on_client_connect(on_connect)
        self.url = f"http://127.0.0.1:{self.server.get_port()}/"

    def stop(self) -> None:
        self.server.stop()


def _listen(app, marks: dict) -> None:
    """Record the app's first connect, object sent and views built (epoch s) in ``marks``."""
    for event, key in (("client_connected", "server_connect"), ("login_received", "server_login"),
                       ("object_sent", "scene_sent"), ("client_ready", "server_done")):
        app.listen(event, lambda *a, key=key: marks.setdefault(key, time.time()))


BREAKDOWN = (
    ("connected", "viser client booted, websocket up"),
    ("server_connect", "server's connect callback (client drew a frame, sent its camera)"),
    ("login_click", "test browser starts typing the key (annotator only)"),
    ("server_login", "server's login handler gets the key (annotator only)"),
    ("scene_sent", "object queued by the server"),
    ("server_done", "server done with the connect"),
    ("mesh_received", "mesh messages reached the page"),
    ("mesh_drawn", "first frame issuing draws of all faces (WebGL)"),
    ("mesh_rendered", "that frame finished by the GPU (SwiftShader): FIRST RENDER"),
    ("on_screen", "a screenshot then shows both part colours (upper bound)"),
)


def main() -> None:
    """Print the first-render figures with their breakdown, and the click figures."""
    import argparse
    import os

    from annotator.app import VIEWS, start_annotator
    from annotator.browser import Browser
    from annotator.scene import PART_PALETTE
    from db import Store
    from server.auth import create_key

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="cold page loads of each kind")
    args = ap.parse_args()

    path = Path(tempfile.mkdtemp()) / "partgrasp.sqlite"
    n_faces = build(path)
    with Store(path) as store:
        _, key = create_key(store, "tutor", label="bench")
    load0 = os.getloadavg()[0]
    colours = (PART_PALETTE[0], PART_PALETTE[1])
    floor, ours, sent = [], [], []
    for _ in range(args.repeats):
        f = Floor()
        try:
            floor.append(first_render(f, f.n_faces, colours, f.marks))
        finally:
            f.stop()
        handle = start_annotator(path, port=0)
        marks: dict[str, float] = {}
        _listen(handle.app, marks)
        handle.app.listen("client_ready", lambda cid, cv: sent.append(sum(
            h.vertices.nbytes + h.faces.nbytes for h in cv.views["Label"].mesh.handles)))
        try:
            ours.append(first_render(handle, n_faces, colours, marks, key))
        finally:
            handle.stop()

    # Click-to-recolour and first view switches on one more page, once it has settled.
    handle = start_annotator(path, port=0)
    try:
        with Browser(handle, width=1000, height=700) as b:
            b.open(key)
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
            switches = {}
            for name in (*VIEWS[1:], "Label"):
                t = time.perf_counter()
                handle.app.show_view(b.client_id, name)
                switches[name] = time.perf_counter() - t
    finally:
        handle.stop()
    load1 = os.getloadavg()[0]

    def med(runs, key):  # nan for a mark the runs lack (the floor has no login)
        return float(np.median([r.get(key, np.nan) for r in runs]))

    def spread(runs, key, unit="s"):
        v = [r[key] for r in runs]
        return (f"median {np.median(v):.2f} {unit} (min {min(v):.2f}, max {max(v):.2f}, "
                f"n={len(v)})")

    print(f"object: {n_faces} faces, 2 segments, {sent[-1] / 1e6:.2f} MB of vertices and faces "
          f"sent; load average {load0:.1f} at start, {load1:.1f} at end, on {os.cpu_count()} "
          "cores; software WebGL (SwiftShader), 1000x700 px, fresh browser profile per load")
    print("first render (page load to the object in its part colours rendered, login "
          f"included): {spread(ours, 'mesh_rendered')} (target < 3 s)")
    for r in ours:
        r["from_login"] = r["mesh_rendered"] - r["server_login"]
    print(f"  of it from the server getting the key: {spread(ours, 'from_login')}")
    print("empty-page floor (bare viser page to two coloured boxes rendered):  "
          f"{spread(floor, 'mesh_rendered')}; ours "
          f"{med(ours, 'mesh_rendered') - med(floor, 'mesh_rendered'):+.2f} s over it")
    print(f"screenshot confirming both colours: ours {spread(ours, 'on_screen')}, floor "
          f"{spread(floor, 'on_screen')}")
    print(f"browser CPU (all Chromium processes) from page load to that screenshot: ours "
          f"{spread(ours, 'cpu_s', 'CPU-s')}, floor {spread(floor, 'cpu_s', 'CPU-s')}")
    print("breakdown, medians in s from page load:                                floor |  ours")
    for key, what in BREAKDOWN:
        print(f"  {what:<70} {med(floor, key):5.2f} | {med(ours, key):5.2f}")
    print(f"server's share: login handler until the object is queued "
          f"{med(ours, 'scene_sent') - med(ours, 'server_login'):.3f} s, until done "
          f"{med(ours, 'server_done') - med(ours, 'server_login'):.3f} s")
    print(f"click-to-recolour, server side (real clicks, n={len(clicks)}): median "
          f"{1000 * np.median(clicks):.1f} ms, max {1000 * np.max(clicks):.1f} ms "
          "(target < 100 ms)")
    print(f"label a segment + recolour, server side (n={len(labels)}): median "
          f"{1000 * np.median(labels):.1f} ms, max {1000 * np.max(labels):.1f} ms")
    print("first switch to each view, server side (builds it): "
          + ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in switches.items()))


if __name__ == "__main__":
    main()
