"""The parser assembled from ``server.commands``: light to import, every command reachable
from ``server.cli``, the shared option groups the same wherever they are used."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from server import cli

HEAVY = {"numpy", "trimesh", "tqdm", "scipy", "pybullet", "viser", "fastapi", "uvicorn",
         "db", "planner", "annotator"}


def _leaves(parser, prefix=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if parser.get_default("func") is not None:
        yield prefix, parser
    for sub in subs:
        for name, child in sub.choices.items():
            yield from _leaves(child, (*prefix, name))


def _options(parser) -> dict[str, tuple]:
    return {a.dest: (tuple(a.option_strings), a.default, a.type, a.choices, a.required,
                     a.metavar, a.help)
            for a in parser._actions if not isinstance(a, argparse._HelpAction)}


def test_importing_the_cli_loads_nothing_heavy():
    code = "import sys, server.cli; print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                check=True).stdout.split())
    assert "server" in loaded
    assert loaded & HEAVY == set()


def test_every_command_function_is_importable_from_server_cli():
    leaves = dict(_leaves(cli.build_parser()))
    funcs = {parser.get_default("func") for parser in leaves.values()}
    assert len(leaves) == len(funcs) == 25  # demo, demo robot, serve, ..., jobs resume
    assert {f.__name__ for f in funcs} == {n for n in cli.__all__ if n.startswith("cmd_")}
    for func in funcs:
        assert getattr(cli, func.__name__) is func


@pytest.mark.parametrize("group", ["keys", "dataset", "db", "objects", "hands", "templates",
                                   "weights", "jobs"])
def test_a_group_without_its_action_is_a_usage_error(capsys, group):
    with pytest.raises(SystemExit) as info:
        cli.main([group])
    assert info.value.code == 2
    assert capsys.readouterr().err.endswith(
        f"partgrasp {group}: error: the following arguments are required: ACTION\n")


def test_shared_option_groups_are_the_same_everywhere():
    leaves = {" ".join(p): _options(parser) for p, parser in _leaves(cli.build_parser())}
    job = ("hand", "seed", "labels", "workers", "background", "backend", "ray_address")
    for name in ("templates build", "evaluate", "weights fit"):
        assert {k: leaves[name][k] for k in job} == {k: leaves["evaluate"][k] for k in job}
    backend = ("backend", "ray_address")
    assert ({k: leaves["jobs resume"][k] for k in backend}
            == {k: leaves["evaluate"][k] for k in backend})
    serve = ("host", "api_port", "ui_host", "ui_port")
    assert {k: leaves["demo"][k] for k in serve} == {k: leaves["serve"][k] for k in serve}
    assert leaves["plan"]["object"] == leaves["render"]["object"] == (
        ("--object",), None, None, None, True, "ID", "object id or name")
    assert leaves["segment"]["object"][4] is False  # MESH or --object
    for name in ("segment", "plan", "evaluate", "demo robot"):
        assert leaves[name]["json"][:2] == (("--json",), None)
