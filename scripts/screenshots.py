"""Make the README screenshots from the real app: docs/ui_labelling.png and docs/ui_grasps.png.

Builds a small store in a temporary folder (four hammers at resolution 24 with
their ground-truth parts, Panda grasps on one handle), starts the annotator,
opens it in headless Chromium and saves the labelling view and the grasp view.
Run from the repository root: ``python -m scripts.screenshots`` (about 40 s).
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"


def main() -> None:
    from PIL import Image

    from annotator.app import start_annotator
    from annotator.browser import Browser
    from server.auth import create_key
    from tests.annotator.conftest import build_store

    path = Path(tempfile.mkdtemp()) / "partgrasp.sqlite"
    store = build_store(path, grasps=6)
    _, key = create_key(store, "tutor", label="screenshots")
    store.close()
    handle = start_annotator(path, port=0)
    DOCS.mkdir(exist_ok=True)
    try:
        with Browser(handle, width=1280, height=800) as b:
            b.open(key)
            label = b.views.views["Label"]
            label.select_segment(0)
            b.dismiss_notifications()
            Image.fromarray(b.settle()).save(DOCS / "ui_labelling.png")
            drawn = threading.Event()
            handle.app.listen("grasps_drawn", lambda v, n: drawn.set())
            b.click_button("Grasps")
            drawn.wait(30)
            b.dismiss_notifications()
            Image.fromarray(b.settle()).save(DOCS / "ui_grasps.png")
    finally:
        handle.stop()
    print(f"wrote {DOCS / 'ui_labelling.png'} and {DOCS / 'ui_grasps.png'}")


if __name__ == "__main__":
    main()
