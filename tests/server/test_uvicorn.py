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
        assert robot.main(["--url", srv.url, "--key", key, "--max-grasps", "3"]) == 0
        out = capsys.readouterr().out
        lines = [ln.split() for ln in out.splitlines()[1:] if ln.strip()[:1].isdigit()]
        assert [int(ln[1]) for ln in lines] == ids  # template ids, best first
        assert [ln[2] for ln in lines] == ["handle", "head"]
        assert np.isclose(float(lines[0][3]), 0.9)
        assert robot.main(["--url", srv.url, "--key", "pg_wrong"]) == 1
        assert "401" in capsys.readouterr().err
