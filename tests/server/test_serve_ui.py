"""Where the servers listen: the UI on ``--ui-host`` (loopback by default), apart from the API."""

import ipaddress

from server.cli import build_parser
from server.commands.demo import trial_viewer
from server.commands.serve import server_settings
from server.serve import start_ui
from tests.server.apiutil import make_settings


def test_exposing_the_api_leaves_the_ui_on_loopback(tmp_path):
    args = build_parser().parse_args(["--home", str(tmp_path), "serve", "--host", "0.0.0.0",
                                      "--ui-port", "0"])
    settings = server_settings(args)
    assert (settings.host, settings.ui_host) == ("0.0.0.0", "127.0.0.1")
    handle = start_ui(settings)
    try:
        assert handle.gate.addresses and all(
            ipaddress.ip_address(a).is_loopback for a in handle.gate.addresses)
        assert handle.url == f"http://127.0.0.1:{handle.port}/"
        assert handle.server.get_host() == "127.0.0.1"  # viser itself, behind the gate
    finally:
        handle.stop()
    args = build_parser().parse_args(["serve", "--ui-host", "0.0.0.0"])
    assert server_settings(args).ui_host == "0.0.0.0"


def test_the_ui_host_option_of_ui_and_demo(tmp_path):
    parse = build_parser().parse_args
    assert parse(["ui"]).ui_host == "127.0.0.1"
    assert parse(["ui", "--ui-host", "::1"]).ui_host == "::1"
    assert parse(["ui", "--host", "0.0.0.0"]).ui_host == "0.0.0.0"  # the old spelling
    assert parse(["demo", "--ui-host", "0.0.0.0"]).ui_host == "0.0.0.0"
    assert make_settings(tmp_path).ui_host == "127.0.0.1"


def test_the_robot_demo_viewer_binds_loopback_unless_told(tmp_path):
    args = build_parser().parse_args(["demo", "robot", "--category", "hammer",
                                      "--gui-port", "0"])
    assert args.gui_host == "127.0.0.1"
    viewer = trial_viewer(args.gui_host, args.gui_port)
    try:
        assert viewer.get_host() == "127.0.0.1"
    finally:
        viewer.stop()
