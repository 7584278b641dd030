"""``partgrasp serve``: the PARTGRASP_* settings hold unless an option is given, a busy API port
is one line (exit 2) before the UI starts, and the store's files are private."""

from __future__ import annotations

import socket
import stat

import pytest

from db.store import open_store
from server import cli, serve
from server.commands.serve import server_settings


def _settings(home, *argv):
    return server_settings(cli.build_parser().parse_args(["--home", str(home), "serve", *argv]))


def test_settings_hold_when_no_option_is_given(tmp_path, monkeypatch):
    monkeypatch.setenv("PARTGRASP_HOST", "0.0.0.0")
    monkeypatch.setenv("PARTGRASP_API_PORT", "8123")
    monkeypatch.setenv("PARTGRASP_UI_PORT", "8124")
    s = _settings(tmp_path)
    assert (s.host, s.api_port, s.ui_port, s.check_db) == ("0.0.0.0", 8123, 8124, True)
    s = _settings(tmp_path, "--host", "127.0.0.1", "--api-port", "9000", "--skip-db-check")
    assert (s.host, s.api_port, s.ui_port, s.check_db) == ("127.0.0.1", 9000, 8124, False)
    monkeypatch.delenv("PARTGRASP_HOST")
    monkeypatch.delenv("PARTGRASP_API_PORT")
    monkeypatch.delenv("PARTGRASP_UI_PORT")
    s = _settings(tmp_path)
    assert (s.host, s.api_port, s.ui_port) == ("127.0.0.1", 8000, 8080)  # the defaults


def test_a_bad_setting_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PARTGRASP_API_PORT", "eighty")
    assert cli.main(["--home", str(tmp_path), "serve"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("partgrasp: error: PARTGRASP_API_PORT")


def test_a_busy_api_port_is_one_line_and_the_ui_does_not_start(tmp_path, monkeypatch, capsys):
    started = []
    monkeypatch.setattr(serve, "start_ui", lambda settings: started.append(settings))
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = cli.main(["--home", str(tmp_path), "serve", "--api-port", str(port),
                         "--ui-port", "0"])
    err = capsys.readouterr().err
    assert code == 2 and err == (f"partgrasp: error: port {port} on 127.0.0.1 is in use: stop "
                                 "what listens there, or choose another with --api-port "
                                 "(PARTGRASP_API_PORT)\n")
    assert started == []


def test_the_data_folder_and_database_files_are_private(tmp_path):
    home = tmp_path / "new"
    with open_store(home) as store:
        store.create_job("weights_fit", {})  # a write: the WAL and its index exist now
        files = sorted(p.name for p in home.iterdir())
        assert files == ["partgrasp.sqlite", "partgrasp.sqlite-shm", "partgrasp.sqlite-wal"]
        modes = {name: stat.S_IMODE((home / name).stat().st_mode) for name in files}
    assert stat.S_IMODE(home.stat().st_mode) == 0o700
    assert modes == dict.fromkeys(files, 0o600)


@pytest.mark.parametrize("host, shown", [("127.0.0.1", "127.0.0.1"), ("::1", "::1")])
def test_the_ui_address_is_the_configured_host(host, shown):
    assert serve._public_host(host) == shown
    assert serve._public_host("0.0.0.0") == socket.getfqdn()  # a name, never a Host header
