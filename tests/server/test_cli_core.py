"""The ``partgrasp`` command line: the offline commands of issues 2-4, end to end."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
import trimesh

from db import Store
from server.cli import build_parser, main

COMMANDS = ("demo", "dataset", "import", "db", "objects", "segment", "hands", "plan", "render",
            "quality")


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def home(tmp_path, monkeypatch):
    h = tmp_path / "home"
    monkeypatch.setenv("PARTGRASP_HOME", str(h))
    return h


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def _leaf_commands(parser, prefix=()):
    import argparse

    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix
        return
    for name, child in subs[0].choices.items():
        yield from _leaf_commands(child, (*prefix, name))


@pytest.mark.parametrize("command", list(_leaf_commands(build_parser())), ids=" ".join)
def test_every_command_has_help(capsys, command):
    with pytest.raises(SystemExit) as info:
        main([*command, "--help"])
    assert info.value.code == 0
    assert "usage: partgrasp " + " ".join(command) in capsys.readouterr().out


def test_dataset_generate_into_db(capsys, home, tmp_path):
    out_dir = tmp_path / "d"
    code, out, _ = run(capsys, "dataset", "generate", "--out", str(out_dir), "--seed", "3",
                       "--count", "hammer=2", "--count", "mug=1", "--only", "--into-db")
    assert code == 0, out
    manifest = json.loads((out_dir / "manifest.json").read_text())
    names = sorted(o["name"] for o in manifest["objects"])
    assert names == ["hammer_000", "hammer_001", "mug_000"]
    parts = json.loads((out_dir / "hammer" / "hammer_000.parts.json").read_text())
    mesh = trimesh.load(out_dir / "hammer" / "hammer_000.ply", process=False)
    assert len(parts["face_parts"]) == len(mesh.faces)
    assert set(parts["face_parts"]) == {"head", "handle"}
    with Store(home / "partgrasp.sqlite") as store:
        stored = {o.name: o for o in store.list_objects()}
        assert sorted(stored) == names
        v, f = store.object_mesh(stored["hammer_000"].id)
    np.testing.assert_array_equal(f, mesh.faces)
    # a second run stores nothing twice
    code, out, _ = run(capsys, "dataset", "generate", "--out", str(out_dir), "--seed", "3",
                       "--count", "hammer=2", "--only", "--into-db")
    assert code == 0 and "0 objects" in out and "2 already there" in out


@pytest.mark.parametrize(
    "count, message",
    [("hammer", "CATEGORY=N"), ("anvil=3", "unknown category 'anvil'"),
     ("mug=two", "whole number"), ("mug=-1", "between 0 and 10000")],
)
def test_dataset_generate_rejects_bad_counts(capsys, home, tmp_path, count, message):
    code, _, err = run(capsys, "dataset", "generate", "--out", str(tmp_path / "d"),
                       "--count", count)
    assert code == 2
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "d").exists()


def test_dataset_count_overrides_one_category(monkeypatch, tmp_path):
    from planner import dataset

    seen = {}

    def fake_generate(counts, **kwargs):  # record what the CLI asked for, generate nothing
        seen.update(counts)
        return []

    monkeypatch.setattr(dataset, "generate_dataset", fake_generate)
    assert main(["dataset", "generate", "--out", str(tmp_path / "d"),
                 "--count", "spray_bottle=12"]) == 0
    assert seen == {**dataset.default_counts(), "spray_bottle": 12}


def _box_file(tmp_path, name="box.stl", scale=1.0):
    path = tmp_path / name
    trimesh.creation.box(extents=(0.03 * scale, 0.03 * scale, 0.3 * scale)).export(path)
    return path


def test_import_stores_and_reports(capsys, home, tmp_path):
    code, out, _ = run(capsys, "import", str(_box_file(tmp_path, scale=1000)), "--category",
                       "hammer", "--units", "mm", "--name", "stick")
    assert code == 0
    assert "scaled from mm to metres" in out and "watertight" in out
    with Store(home / "partgrasp.sqlite") as store:
        obj = store.find_object("stick")
        assert obj.source == "imported"
        assert obj.extents.max() == pytest.approx(0.3)


def test_import_rejects_with_one_line_and_stores_nothing(capsys, home, tmp_path):
    bad = tmp_path / "empty.obj"
    bad.write_bytes(b"")
    code, _, err = run(capsys, "import", str(bad), "--category", "hammer")
    assert code == 2 and "empty file" in err and err.count("\n") == 1
    # units mistake: a 300 m hammer
    code, _, err = run(capsys, "import", str(_box_file(tmp_path, scale=1000)), "--category",
                       "hammer")
    assert code == 2 and "--units mm" in err
    code, _, err = run(capsys, "import", str(_box_file(tmp_path)), "--category", "anvil")
    assert code == 2 and "unknown category" in err
    code, out, _ = run(capsys, "db", "info")
    assert "objects: 0" in out


def test_import_of_several_shells_stores_one_object(capsys, home, tmp_path):
    a = trimesh.creation.box(extents=(0.03, 0.03, 0.3))
    b = trimesh.creation.box(extents=(0.1, 0.03, 0.03))
    b.apply_translation([0.0, 0.0, 0.15])  # a cross-piece through the top of the stick
    c = trimesh.creation.box(extents=(0.03, 0.03, 0.03))
    c.apply_translation([0.2, 0.0, 0.0])  # and a block apart from both
    path = tmp_path / "three.obj"
    trimesh.util.concatenate([a, b, c]).export(path)
    code, out, _ = run(capsys, "import", str(path), "--category", "hammer")
    assert code == 0
    assert "united 2 overlapping or touching shells into 1 body" in out
    assert "kept 1 shell that touches no other as a separate body" in out
    with Store(home / "partgrasp.sqlite") as store:
        (obj,) = store.list_objects()
        assert obj.name == "three"


def test_import_refusals_name_the_command_line_options(capsys, home, tmp_path):
    balls = trimesh.util.concatenate([
        trimesh.creation.icosphere(subdivisions=1, radius=0.01).apply_translation([0.03 * k, 0, 0])
        for k in range(70)])
    path = tmp_path / "balls.ply"
    balls.export(path)
    code, _, err = run(capsys, "import", str(path), "--category", "hammer")
    assert code == 2 and "70 separate shells, more than the limit of 64" in err
    assert err.rstrip().endswith("use --largest-body (keeps only the largest, 1.4% of the "
                                 "surface area)")
    code, _, err = run(capsys, "import", str(path), "--category", "hammer", "--max-faces", "100")
    assert code == 2 and "PLY declares 5600 faces, more than the limit of 100" in err
    assert err.rstrip().endswith("decimate it first or raise the limit with --max-faces 5600")
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    ball.update_faces(~np.any(ball.faces == 0, axis=1))  # a pentagonal hole: stays open
    open_ball = tmp_path / "open.ply"
    ball.export(open_ball)
    code, _, err = run(capsys, "import", str(open_ball), "--category", "hammer",
                       "--require-watertight")
    assert code == 2 and err.rstrip().endswith(
        "close it in a mesh editor or import without --require-watertight")
    assert "keep_largest" not in err and "ImportLimits" not in err
    code, out, _ = run(capsys, "db", "info")
    assert "objects: 0" in out


def test_db_check_finds_a_corrupted_row(capsys, home, tmp_path):
    run(capsys, "import", str(_box_file(tmp_path)), "--category", "hammer")
    code, out, _ = run(capsys, "db", "check")
    assert code == 0 and "ok" in out
    con = sqlite3.connect(home / "partgrasp.sqlite")
    con.execute("UPDATE meshes SET data = X'00'")
    con.commit()
    con.close()
    code, out, _ = run(capsys, "db", "check")
    assert code == 1 and "problem" in out


def test_quality_command(capsys, tmp_path):
    # three contacts 120 degrees apart on a unit sphere's equator: force closure
    angles = np.deg2rad([0, 120, 240])
    points = np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    spec = {"points": points.tolist(), "normals": points.tolist(),
            "center_of_mass": [0, 0, 0], "radius": 1.0}
    path = tmp_path / "c.json"
    path.write_text(json.dumps(spec))
    code, out, _ = run(capsys, "quality", "--contacts", str(path), "--mu", "0.5")
    result = json.loads(out)
    assert code == 0 and result["force_closure"] and result["epsilon"] > 0
    code, out, _ = run(capsys, "quality", "--contacts", str(path), "--mu", "0")
    assert not json.loads(out)["force_closure"]
    path.write_text("{not json")
    code, _, err = run(capsys, "quality", "--contacts", str(path))
    assert code == 2 and "not valid JSON" in err


def test_unknown_object_is_a_clear_error(capsys, home):
    code, _, err = run(capsys, "plan", "--object", "nothing_here", "--part", "handle",
                       "--hand", "panda", "--grasps", "1")
    assert code == 2 and "nothing_here" in err


def test_hands_list_shows_builtins(capsys, home):
    code, out, _ = run(capsys, "hands", "list")
    assert code == 0
    assert "panda" in out and "2 fingers" in out
    assert "barrett_bh8" in out and "3 fingers" in out


def test_segment_mesh_file_writes_one_entry_per_input_face(capsys, tmp_path):
    from planner import dataset

    obj = dataset.generate_object("hammer", 0, 0, resolution=24)
    mesh_path = tmp_path / "hammer.ply"
    trimesh.Trimesh(obj.vertices, obj.faces, process=False).export(mesh_path)
    out = tmp_path / "seg.json"
    code, stdout, _ = run(capsys, "segment", str(mesh_path), "--json", str(out))
    assert code == 0, stdout
    result = json.loads(out.read_text())
    n = len(obj.faces)
    assert result["faces"] == n
    for key in ("sdf", "sdf_normalized", "segment"):
        assert len(result[key]) == n
    assert result["n_segments"] == len(set(result["segment"])) >= 2
    assert min(result["sdf_normalized"]) >= 0 and max(result["sdf_normalized"]) <= 1
    # the handle is a few centimetres thick: metric SDF, not normalised
    sdf = np.array(result["sdf"])
    handle = obj.face_part == obj.part_names.index("handle")
    assert 0.01 < np.median(sdf[handle]) < 0.06
    assert isinstance(result["time_s"], dict)


@pytest.mark.parametrize(
    "option, value, message",
    [("--clusters", "0", "--clusters"), ("--smoothing", "-1", "--smoothing"),
     ("--rays", "0", "--rays"), ("--cone-angle", "200", "--cone-angle")],
)
def test_segment_rejects_bad_parameters(capsys, tmp_path, option, value, message):
    code, _, err = run(capsys, "segment", str(_box_file(tmp_path)), "--json",
                       str(tmp_path / "o.json"), option, value)
    assert code == 2 and message in err
    assert not (tmp_path / "o.json").exists()


@pytest.fixture()
def labelled_hammer(home):
    """A store with one generated hammer whose ground-truth parts are its labels."""
    from planner import dataset
    from server import pipeline

    obj = dataset.generate_object("hammer", 1, 0, resolution=24)
    home.mkdir(parents=True)
    with Store(home / "partgrasp.sqlite") as store:
        pipeline.store_generated(store, [obj])
        object_id = store.find_object(obj.name).id
        pipeline.segment_ground_truth(store, object_id)
    return object_id


def test_plan_then_render(capsys, home, tmp_path, labelled_hammer):
    from PIL import Image

    report_path = tmp_path / "plan.json"
    code, out, err = run(capsys, "plan", "--object", str(labelled_hammer), "--part", "handle",
                         "--hand", "panda", "--grasps", "2", "--seed", "1", "--json",
                         str(report_path))
    assert code == 0, err
    report = json.loads(report_path.read_text())
    assert len(report["grasps"]) == 2
    assert all(g["force_closure"] and g["epsilon"] > 0 for g in report["grasps"])
    with Store(home / "partgrasp.sqlite") as store:
        stored = store.list_grasps(object_id=labelled_hammer)
    assert [g.id for g in stored] == [g["id"] for g in report["grasps"]]
    assert all(g.seed == 1 and g.part_name == "handle" for g in stored)

    png = tmp_path / "g.png"
    code, _, err = run(capsys, "render", "--object", str(labelled_hammer), "--grasp",
                       str(stored[0].id), "--png", str(png), "--width", "320", "--height", "240")
    assert code == 0, err
    pixels = np.asarray(Image.open(png).convert("RGB")).reshape(-1, 3).astype(int)
    handle_blue = np.abs(pixels - [31, 120, 181]).sum(axis=1) < 40
    head_orange = np.abs(pixels - [217, 94, 3]).sum(axis=1) < 40
    assert handle_blue.sum() > 100 and head_orange.sum() > 20  # both parts drawn in colour

    code, _, err = run(capsys, "render", "--object", str(labelled_hammer), "--grasp", "999",
                       "--png", str(png))
    assert code == 2 and "999" in err


def test_plan_refuses_unknown_part_and_hand(capsys, home, labelled_hammer):
    code, _, err = run(capsys, "plan", "--object", str(labelled_hammer), "--part", "blade",
                       "--hand", "panda", "--grasps", "1")
    assert code == 2 and "no part 'blade'" in err
    code, _, err = run(capsys, "plan", "--object", str(labelled_hammer), "--part", "handle",
                       "--hand", "claw9000", "--grasps", "1")
    assert code == 2 and "claw9000" in err


def test_ensure_categories_keeps_part_names_tutors_added(tmp_path):
    from dataclasses import replace

    from planner import categories
    from planner.categories import PartSpec
    from server import pipeline

    with Store(tmp_path / "s.sqlite") as store:
        pipeline.ensure_categories(store)
        mug = categories.get("mug")
        store.ensure_categories([replace(mug, parts=mug.parts + (PartSpec("lid", "none"),))])
        pipeline.ensure_categories(store)  # e.g. the next start, or the next import
        assert store.get_category("mug").part_names == ("body", "handle", "lid")
