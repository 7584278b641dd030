"""Against a real uvicorn on 127.0.0.1 (a free port): health, keys, and the example robot client."""

import importlib.util
from pathlib import Path

import httpx
import numpy as np

from server.auth import HEADER, create_key
from server.serve import BackgroundServer
from tests.server.apiutil import make_settings, template_row, translation

ROOT = Path(__file__).resolve().parents[2]


def _example():
    spec = importlib.util.spec_from_file_location("robot_client",
                                                  ROOT / "examples" / "robot_client.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_real_server_and_example_client(tmp_path, capsys):
    with BackgroundServer(make_settings(tmp_path)) as srv:
        assert srv.port > 0 and srv.url == f"http://127.0.0.1:{srv.port}/"
        store = srv.app.state.store()
        _, key = create_key(store, "robot")
        ids = store.add_templates([
            template_row("hammer", "handle", 0.9, T_part_tcp=translation(0.0, 0.05, 0.0)),
            template_row("hammer", "head", 0.6)])
        with httpx.Client(base_url=srv.url, timeout=60) as client:
            assert client.get("/health").json()["status"] == "ok"
            assert client.get("/api/v1/hands").status_code == 401
            r = client.get("/api/v1/templates", params={"category": "hammer"},
                           headers={HEADER: key})
            assert [t["id"] for t in r.json()["items"]] == ids
        robot = _example()
        assert robot.main(["--url", srv.url, "--key", key, "--max-grasps", "6",
                           "--include-unverified"]) == 0
        out = capsys.readouterr().out
        lines = [ln.split() for ln in out.splitlines()[1:] if ln.strip()[:1].isdigit()]
        rows = {int(ln[1]): ln for ln in lines if ln[2] == "template"}
        assert set(rows) == set(ids)  # both templates, verified or with their reason
        assert [rows[i][3] for i in ids] == ["handle", "head"]
        assert np.isclose(float(rows[ids[0]][4]), 0.9)
        verified = [ln[-1] == "yes" for ln in lines]
        assert verified == sorted(verified, reverse=True)  # verified ones first
        assert robot.main(["--url", srv.url, "--key", "pg_wrong"]) == 1
        assert "401" in capsys.readouterr().err


def test_partgrasp_serve_logs_addresses_and_stops_on_ctrl_c(tmp_path):
    """`partgrasp serve` on free ports: API and UI in one process, clean exit on SIGINT."""
    import re
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "--home", str(tmp_path / "home"), "serve",
         "--api-port", "0", "--ui-port", "0"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines, api = [], None
        deadline = time.monotonic() + 60
        while api is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"REST API on (http://127\.0\.0\.1:\d+/)", line)
            api = m.group(1) if m else None
        assert api is not None, "".join(lines)
        ui = re.search(r"labelling UI on (http://127\.0\.0\.1:\d+/)", "".join(lines))
        assert ui is not None, "".join(lines)
        with httpx.Client(base_url=api, timeout=30) as client:
            assert client.get("/health").json()["ui"] is True
            r = client.get("/ui", follow_redirects=False)
            assert r.status_code == 307 and r.headers["location"] == ui.group(1)
        assert httpx.get(ui.group(1), timeout=30).status_code == 200  # viser answers
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "labelling UI stopped" in out and "REST API stopped" in out
