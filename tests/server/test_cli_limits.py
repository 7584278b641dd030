"""The CLI door gets the API's rules: names follow ``planner.categories.check_name`` and sizes
the bounds of ``server.limits``; anything else is one line on stderr, exit 2, nothing stored."""

from __future__ import annotations

import json

import pytest
import trimesh

from db import Store
from planner import dataset
from planner.hands import BUILTIN_HANDS
from server import pipeline
from server.cli import main

LONG = "x" * 200_000
HUGE = str(10**23)  # beyond SQLite's integers: was an OverflowError traceback


@pytest.fixture(scope="module")
def _template(tmp_path_factory):
    """A store with one labelled hammer (ground-truth parts), a box mesh and a contacts file."""
    root = tmp_path_factory.mktemp("cli-limits")
    with Store(root / "partgrasp.sqlite") as store:
        pipeline.store_generated(store, [dataset.generate_object("hammer", 1, 0, resolution=24)])
        pipeline.segment_ground_truth(store, store.list_objects()[0].id)
    box = trimesh.creation.box(extents=(0.03, 0.03, 0.3))
    box.export(root / "box.stl")
    box.export(root / "my box.stl")  # a file name that is no object name
    contacts = {"points": [[0.01, 0, 0], [-0.01, 0, 0]], "normals": [[1, 0, 0], [-1, 0, 0]],
                "center_of_mass": [0, 0, 0], "radius": 0.05}
    (root / "contacts.json").write_text(json.dumps(contacts))
    descriptor = json.loads(BUILTIN_HANDS["panda"].read_text())
    (root / "hand.json").write_text(json.dumps({**descriptor, "name": "my hand"}))
    return root


@pytest.fixture
def home(_template, tmp_path):
    """A fresh copy of the template store; ``home / f`` are the template's files."""
    import shutil

    shutil.copytree(_template, tmp_path / "home")
    return tmp_path / "home"


def _stored(home) -> tuple:
    """Everything the refused commands could have stored."""
    with Store(home / "partgrasp.sqlite") as store:
        return (store.counts(), [o.name for o in store.list_objects()],
                [k.label for k in store.list_api_keys()], [h.name for h in store.list_hands()])


def _urdf() -> str:
    return str(BUILTIN_HANDS["panda"].parent / "panda_hand.urdf")


CASES = [
    # names: the API's rule, whatever the command
    (["import", "{home}/box.stl", "--category", "hammer", "--name", "a b"],
     "--name: the object name may hold only letters, digits, '_', '.' and '-'"),
    (["import", "{home}/box.stl", "--category", "hammer", "--name", "x" * 65],
     "--name: the object name is 65 characters long; at most 64 are allowed"),
    (["import", "{home}/box.stl", "--category", "hammer", "--name", "box\n"],
     "--name: the object name may hold only"),
    (["import", "{home}/my box.stl", "--category", "hammer"],
     "--name (default: the file name): the object name may hold only"),
    (["import", "{home}/box.stl", "--category", LONG],
     "--category: the category name is 200000 characters long"),
    (["objects", "list", "--category", "teapot"], "--category: unknown category 'teapot'"),
    (["templates", "list", "--category", "hammer", "--part", "<b>"],
     "--part: the part name may hold only"),
    (["templates", "list", "--category", "hammer", "--task", "hand over"],
     "--task: the task name may hold only"),
    (["templates", "list", "--category", "hammer", "--hand", LONG],
     "--hand: the hand name is 200000 characters long"),
    (["plan", "--object", "hammer_001", "--part", LONG, "--hand", "panda", "--grasps", "1"],
     "--part: the part name is 200000 characters long"),
    (["plan", "--object", "hammer_001", "--part", "handle", "--hand", "a/b", "--grasps", "1"],
     "--hand: the hand name may hold only"),
    (["templates", "build", "--category", "hammer", "--hand", "pan da"],
     "hand must be a name, got 'pan da'"),
    (["evaluate", "--category", LONG, "--background"], "category must be a name"),
    (["demo", "robot", "--category", "a b"], "--category: the category name may hold only"),
    (["demo", "robot", "--category", "hammer", "--task", "x y"], "--task: the task name"),
    (["dataset", "generate", "--out", "{home}/d", "--count", "a b=3"],
     "--count: the category name may hold only"),
    (["keys", "create", "--role", "tutor", "--label", "x" * 201],
     "the key's label is 201 characters long; at most 200 are allowed"),
    (["hands", "add", _urdf(), "--descriptor", "{home}/hand.json"],
     "the hand name may hold only"),
    # sizes: the API's bounds (server.limits), the same numbers everywhere
    (["plan", "--object", "hammer_001", "--part", "handle", "--hand", "panda",
      "--grasps", "10001"], "--grasps must be between 1 and 10000, got 10001"),
    (["plan", "--object", "hammer_001", "--part", "handle", "--hand", "panda",
      "--grasps", "1", "--seed", HUGE], "--seed must be between 0 and 9223372036854775807"),
    (["plan", "--object", HUGE, "--part", "handle", "--hand", "panda", "--grasps", "1"],
     f"no object with id {HUGE}"),
    (["templates", "build", "--category", "hammer", "--per-part", "201"],
     "per_part must be a whole number from 1 to 200, got 201"),
    (["templates", "build", "--category", "hammer", "--per-part", "201", "--background"],
     "per_part must be a whole number from 1 to 200, got 201"),
    (["evaluate", "--category", "hammer", "--grasps-per-instance", "51"],
     "grasps_per_instance must be a whole number from 1 to 50, got 51"),
    (["weights", "fit", "--grasps-per-instance", "0"],
     "grasps_per_instance must be a whole number from 1 to 50, got 0"),
    (["demo", "robot", "--category", "hammer", "--per-part", "201"],
     "--per-part must be between 1 and 200, got 201"),
    (["demo", "robot", "--category", "hammer", "--seed", HUGE], "--seed must be between 0 and"),
    (["dataset", "generate", "--out", "{home}/d", "--count", "hammer=10001"],
     "--count hammer=N: N must be between 0 and 10000, got 10001"),
    (["dataset", "generate", "--out", "{home}/d", "--resolution", "193"],
     "--resolution must be between 12 and 192, got 193"),
    (["dataset", "generate", "--out", "{home}/d", "--resolution", "0"],
     "--resolution must be between 12 and 192, got 0"),
    (["dataset", "generate", "--out", "{home}/d", "--seed", "-1"],
     "--seed must be between 0 and 9223372036854775807, got -1"),
    (["templates", "list", "--category", "hammer", "--limit", "501"],
     "--limit must be between 1 and 500, got 501"),
    (["templates", "list", "--category", "hammer", "--limit", HUGE], "--limit must be between"),
    (["render", "--object", "hammer_001", "--grasp", HUGE, "--png", "{home}/g.png"],
     "--grasp must be between 1 and 4611686018427387904, got 100000000000000000000000"),
    (["jobs", "cancel", HUGE], "ID must be between 1 and 4611686018427387904"),
    (["jobs", "resume", HUGE], "ID must be between 1 and 4611686018427387904"),
    (["keys", "revoke", HUGE], "ID must be between 1 and 4611686018427387904"),
    (["import", "{home}/box.stl", "--category", "hammer", "--max-faces", "3"],
     "--max-faces must be at least 4, got 3"),
    (["quality", "--contacts", "{home}/contacts.json", "--edges", "17"],
     "'edges' must be an integer from 3 to 16, got 17"),
]


@pytest.mark.parametrize("argv, words", CASES, ids=[" ".join(a)[:60] for a, _ in CASES])
def test_bad_names_and_sizes_are_one_line_exit_2_and_nothing_stored(home, capsys, argv, words):
    before = _stored(home)
    code = main(["--home", str(home), *(a.format(home=home) for a in argv)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("partgrasp: error: ")
    assert words in err
    assert len(err) < 600  # a 200,000-character argument is not echoed
    assert _stored(home) == before
    assert not (home / "d").exists() and not (home / "g.png").exists()


def test_worker_counts_beyond_the_bound_are_refused_before_any_job_is_recorded(home, capsys):
    for argv in (["weights", "fit", "--workers", "65"], ["jobs", "resume", "1", "--workers", "65"]):
        with pytest.raises(SystemExit) as info:
            main(["--home", str(home), *argv])
        assert info.value.code == 2
        assert "argument --workers: must be at most 64, got 65" in capsys.readouterr().err
    assert _stored(home)[0]["jobs"] == 0


def test_names_and_sizes_within_the_bounds_still_pass(home, capsys):
    code = main(["--home", str(home), "import", str(home / "box.stl"), "--category", "hammer",
                 "--name", "x" * 64])
    assert code == 0
    code = main(["--home", str(home), "templates", "list", "--category", "hammer", "--limit",
                 "500", "--part", "handle", "--task", "handover", "--hand", "panda"])
    assert code == 0
    assert _stored(home)[1] == ["hammer_001", "x" * 64]
