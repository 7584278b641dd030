"""Drive the running annotator in Debian's headless Chromium (tests, benchmarks, screenshots).

Playwright's Python package talks to ``/usr/bin/chromium`` (a test tool's
own browser download cannot work on these machines). WebGL renders through
SwiftShader, so the scene settles a few seconds after load: :meth:`Browser.settle`
takes screenshots until two in a row are identical.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time

import numpy as np

CHROMIUM = "/usr/bin/chromium"
FLAGS = ("--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader")
"""Chromium flags that work on these machines (closed network, no GPU)."""


def wait_for(predicate, timeout_s: float = 30.0, interval_s: float = 0.05):
    """Poll ``predicate()`` until it returns something truthy; ``TimeoutError`` otherwise."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise TimeoutError(f"condition not met within {timeout_s} s")


class Browser:
    """A headless Chromium page on the annotator at ``handle.url``.

    Use as a context manager. ``views`` is the connected client's
    :class:`annotator.app.ClientViews` once :meth:`open` returned.
    """

    def __init__(self, handle, *, width: int = 1280, height: int = 800) -> None:
        self.handle, self.width, self.height = handle, width, height
        self._pw = self._ctx = self.page = None
        self.profile_dir: str | None = None  # the fresh Chromium profile, once entered
        self.views = None
        self.client_id = None

    def __enter__(self) -> Browser:
        from playwright.sync_api import sync_playwright

        self._pw = sync_playwright().start()
        self.profile_dir = tempfile.mkdtemp(prefix="partgrasp-chromium-")
        self._ctx = self._pw.chromium.launch_persistent_context(
            self.profile_dir, executable_path=CHROMIUM,
            headless=True, args=list(FLAGS), viewport={"width": self.width, "height": self.height})
        self.page = self._ctx.pages[0] if self._ctx.pages else self._ctx.new_page()
        return self

    def __exit__(self, *exc) -> None:
        if self._ctx is not None:
            self._ctx.close()
        if self._pw is not None:
            self._pw.stop()
        if self.profile_dir is not None:  # a few MB per run otherwise left in /tmp
            shutil.rmtree(self.profile_dir, ignore_errors=True)

    def open(self, key: str, timeout_s: float = 60.0) -> float:
        """Load the page, log in with API key ``key`` and wait until the client's views are
        built; return the seconds."""
        app = self.handle.app
        ready = threading.Event()
        app.listen("client_ready", lambda cid, cv: ready.set())
        t0 = time.perf_counter()
        self.connect(timeout_s)
        self.login(key, timeout_s)
        if not ready.wait(timeout_s):
            raise TimeoutError("the login did not build the views")
        self.views = app.clients[self.client_id]
        self.dismiss_notifications()
        return time.perf_counter() - t0

    def connect(self, timeout_s: float = 60.0) -> None:
        """Load the page and wait until the server shows it the login form."""
        app = self.handle.app
        connected: list[int] = []
        app.listen("client_connected", connected.append)
        self.page.goto(self.handle.url)
        self.page.wait_for_selector("canvas", timeout=timeout_s * 1000)
        (self.client_id,) = wait_for(  # a tuple: client id 0 is falsy
            lambda: connected and connected[-1] in app.clients and (connected[-1],), timeout_s)

    def login(self, key: str, timeout_s: float = 30.0) -> None:
        """Type ``key`` into the login form and press "Log in", as a user does.

        viser sends typed text and clicks through one throttled queue, where a
        click right after the text can replace it: wait until the server holds
        the typed key before clicking.
        """
        cv = self.handle.app.clients[self.client_id]
        self.text_input("API key").fill(key)
        wait_for(lambda: cv.login_form and cv.login_form[1].value == key, timeout_s)
        self.click_button("Log in")

    def dismiss_notifications(self) -> None:
        """Close the "Software WebGL rendering detected" notice so it cannot swallow clicks."""
        for b in self.page.locator(".mantine-Notification-closeButton").all():
            try:
                b.click(timeout=2000)
            except Exception:  # it may close by itself meanwhile
                pass

    def screenshot(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB screenshot of the page."""
        import io

        from PIL import Image

        png = self.page.screenshot()
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def settle(self, timeout_s: float = 30.0, interval_s: float = 0.5) -> np.ndarray:
        """Screenshots until two in a row are identical (the scene has drawn); return it."""
        deadline = time.monotonic() + timeout_s
        last = self.screenshot()
        while time.monotonic() < deadline:
            time.sleep(interval_s)
            shot = self.screenshot()
            if np.array_equal(shot, last):
                return shot
            last = shot
        return last

    def project(self, point_world) -> tuple[float, float]:
        """Page pixel ``(x, y)`` of a world point, from the client's camera (OpenCV frame)."""
        from scipy.spatial.transform import Rotation

        cam = self.handle.app.server.get_clients()[self.client_id].camera
        w, x, y, z = cam.wxyz
        R = Rotation.from_quat([x, y, z, w]).as_matrix()  # camera -> world
        p = R.T @ (np.asarray(point_world, dtype=np.float64) - np.asarray(cam.position))
        box = self.page.locator("canvas").first.bounding_box()
        f = (box["height"] / 2) / np.tan(cam.fov / 2)
        return (box["x"] + box["width"] / 2 + f * p[0] / p[2],
                box["y"] + box["height"] / 2 + f * p[1] / p[2])

    def cpu_seconds(self) -> float:
        """CPU time (user + system, s) used so far by this browser's Chromium processes.

        The browser process is the one started on :attr:`profile_dir`; its renderer,
        GPU (SwiftShader) and utility processes are its descendants. Linux only.
        """
        import os
        from pathlib import Path

        parent, ticks, root = {}, {}, None
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                stat = (d / "stat").read_text()
                cmd = (d / "cmdline").read_bytes()
            except OSError:  # exited meanwhile
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            pid = int(d.name)
            parent[pid] = int(fields[1])
            ticks[pid] = int(fields[11]) + int(fields[12])
            if root is None and self.profile_dir and self.profile_dir.encode() in cmd \
                    and b"--type=" not in cmd:
                root = pid
        total = 0
        for pid in ticks:
            p = pid
            while p not in (root, 0, 1) and p in parent:
                p = parent[p]
            if p == root and root is not None:
                total += ticks[pid]
        return total / os.sysconf("SC_CLK_TCK")

    def text_input(self, label: str):
        """The ``<input>`` of viser's text field ``label`` (its label is no ``<label>``)."""
        row = self.page.locator(".mantine-Flex-root").filter(
            has=self.page.get_by_text(label, exact=True))
        return row.locator("input").first

    def click_world(self, point_world) -> None:
        x, y = self.project(point_world)
        self.page.mouse.click(x, y)

    def click_button(self, name: str) -> None:
        self.page.get_by_role("button", name=name, exact=True).first.click()


def colour_fraction(image: np.ndarray, rgb, tol: int = 60) -> float:
    """Fraction of pixels whose hue-preserving colour is close to ``rgb``.

    Shading scales a colour, so pixels are compared after normalising both to
    unit brightness, and very dark or washed-out pixels are ignored.
    """
    img = image.reshape(-1, 3).astype(np.float64)
    ref = np.asarray(rgb, dtype=np.float64)
    bright = img.max(axis=1)
    ok = (bright > 40) & (img.max(axis=1) - img.min(axis=1) > 30)
    a = img / np.maximum(bright[:, None], 1.0)
    b = ref / max(ref.max(), 1.0)
    close = np.abs(a - b).max(axis=1) * 255 < tol
    return float(np.mean(ok & close))
