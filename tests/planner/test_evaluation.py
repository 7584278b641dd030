"""Leave-one-out folds and summary on a pool with known outcomes; the report files."""

from __future__ import annotations

import numpy as np
import pytest

from planner.evaluation import EvalSettings, PartEvaluation, Pool, folds, n_top, summarise
from planner.report import FIG6, FIG7, PAGE, write_report
from planner.transfer import TransferOutcomes


def _pool():
    """m = 4 instances, 4 grasps (two planned on instance 0, one on 1, one on 2).

    Grasp 0 succeeds everywhere, grasp 1 collides everywhere, grasp 2 succeeds
    only on instance 3, grasp 3 succeeds on 0 and 1 and fails on 3.
    """
    m = 4
    source = np.array([0, 0, 1, 2])
    att = np.ones((4, m), dtype=bool)
    att[np.arange(4), source] = False
    ok = np.array([[1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 1], [1, 1, 0, 0]], dtype=bool)
    col = np.zeros((4, m), dtype=bool)
    col[1] = True
    eps = np.where(ok, 0.1, 0.0)
    on = np.ones((4, m))  # every transfer on the part
    out = TransferOutcomes(att, col, ok, eps, on, att.astype(np.int64))
    return Pool(np.tile(np.eye(4), (4, 1, 1)), source, out), m


W = np.array([-1.0, 0.0, 1.0])  # T = q2 - q0


def test_folds_rank_by_T_without_the_left_out_object():
    pool, m = _pool()
    fs = folds(pool, m, W)
    assert [f.left_out for f in fs] == [0, 1, 2, 3]
    # Fold 3: templates 0..3 all allowed (none planned on 3); T over instances != source, 3.
    f3 = fs[3]
    np.testing.assert_array_equal(f3.templates, [0, 3, 2, 1])
    np.testing.assert_allclose(f3.T, [1.0, 1.0, 0.0, -1.0])
    np.testing.assert_array_equal(f3.success, [True, False, True, False])
    # Fold 0: grasps planned on 0 are not templates; equal T ties break by pool index.
    np.testing.assert_array_equal(fs[0].templates, [2, 3])
    np.testing.assert_allclose(fs[0].T, [0.5, 0.5])
    np.testing.assert_array_equal(fs[0].success, [False, True])


def test_summary_numbers():
    pool, m = _pool()
    fs = folds(pool, m, W)
    opt = [[True], [True], [False], [True]]
    s = summarise([PartEvaluation("hammer", "handle", m, fs, opt)],
                  EvalSettings(top_fraction=0.25, percentages=(25, 50, 100)))
    p = s["parts"][0]
    per_fold_all = [np.mean(f.success) for f in fs]
    assert p["success_all"] == pytest.approx(np.mean(per_fold_all))
    assert p["success_top5"] == pytest.approx(np.mean([f.success[0] for f in fs]))
    assert p["success_top5_optimised"] == pytest.approx(0.75)
    assert p["curve"][-1] == pytest.approx(p["success_all"])
    assert p["curve"][0] == pytest.approx(p["success_top5"])
    assert s["overall"]["pairs"] == sum(len(f.success) for f in fs)
    assert -1.0 <= s["overall"]["spearman_T_success"] <= 1.0
    assert s["categories"]["hammer"]["success_all"] == pytest.approx(p["success_all"])


def test_folds_reject_grasps_off_the_part_and_summarise_the_part_touch():
    pool, m = _pool()
    o = pool.outcomes
    touch = np.ones((4, m))
    touch[3] = 0.25  # grasp 3 closes mostly on another part everywhere
    touch[0, 3] = 0.5  # grasp 0 is half on the part of instance 3: still on it
    pool = Pool(pool.T, pool.source, TransferOutcomes(o.attempted, o.collision, o.force_closure,
                                                      o.epsilon, touch, o.contacts))
    fs = folds(pool, m, W)
    # Grasp 3 (planned on 2) is rejected wherever it is a template: folds 0, 1, 3.
    assert [f.rejected for f in fs] == [1, 1, 0, 1]
    assert all(3 not in f.templates for f in fs)
    np.testing.assert_array_equal(fs[3].templates, [0, 2, 1])
    np.testing.assert_allclose(fs[3].part_touch, [0.5, 1.0, 1.0])
    np.testing.assert_array_equal(fs[3].success, [True, True, False])
    s = summarise([PartEvaluation("hammer", "handle", m, fs, [[True]] * 4,
                                  optimised_part_touch=[[1.0], [None], [0.5], [1.0]])],
                  EvalSettings(top_fraction=0.25, percentages=(25, 100)))
    p = s["parts"][0]
    assert p["part_touch"] == pytest.approx(np.mean([1.0, 1.0, 1.0, 2.5 / 3]))
    assert p["part_touch_top5"] == pytest.approx(np.mean([1.0, 1.0, 1.0, 0.5]))
    assert p["part_touch_top5_optimised"] == pytest.approx(2.5 / 3)  # the fold without contact
    assert p["rejected_off_part"] == pytest.approx(0.75)


def test_n_top():
    assert [n_top(n, 0.05) for n in (0, 1, 19, 20, 21, 40, 41)] == [0, 1, 1, 1, 2, 2, 3]


def test_report_writes_pngs_and_html(tmp_path):
    pool, m = _pool()
    fs = folds(pool, m, W)
    s = summarise([PartEvaluation("hammer", "handle", m, fs, [[True]] * 4)])
    page = write_report(s, tmp_path / "rep", info={"hand": "panda"})
    for name in (FIG6, FIG7):
        assert (tmp_path / "rep" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = page.read_text()
    assert page.name == PAGE and FIG6 in html and FIG7 in html and "handle" in html
    assert "<th>part touch: all</th>" in html and "<td>100.0 %</td>" in html


def _box_grasp():
    import trimesh

    from planner.transfer import make_instance

    m = trimesh.creation.box(extents=[0.03, 0.03, 0.20])
    m.apply_translation([0, 0, 0.10])
    inst = make_instance("box", m.vertices, m.faces, np.arange(len(m.faces)),
                         np.full(len(m.faces), 0.03))
    T = np.eye(4)  # approach along -x onto the part centre, fingers closing along y
    T[:3, :3] = np.column_stack([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    return inst, T


def test_physics_confusion_counts_force_closure_against_the_dynamics():
    pool, m = _pool()
    held = np.array([[1, 1, 0, 1], [0, 0, 0, 0], [1, 0, 0, 1], [1, 0, 0, 0]], dtype=bool)
    pool = Pool(pool.T, pool.source, pool.outcomes, held)
    s = summarise([PartEvaluation("hammer", "handle", m, folds(pool, m, W), [[True]] * 4,
                                  [[True]] * 4)])
    # collision-free transfers: grasp 0 on 1, 2, 3; grasp 2 on 0, 2, 3; grasp 3 on 0, 1, 3
    assert s["parts"][0]["physics_confusion"] == {
        "force_closure_held": 4, "force_closure_dropped": 2, "no_force_closure_held": 1,
        "no_force_closure_dropped": 2, "agreement": pytest.approx(6 / 9), "executed": 9,
        "collisions": 3}
    assert s["overall"]["physics_confusion"] == s["parts"][0]["physics_confusion"]


def test_evaluate_physics_executes_each_collision_free_transfer_by_the_dynamics_protocol(
        monkeypatch):
    import trimesh

    from planner import evaluation
    from planner.evaluation import pool_unit
    from planner.transfer import make_instance

    insts = []
    for k, w in enumerate((0.028, 0.03, 0.032)):
        m = trimesh.creation.box(extents=[w, w, 0.20])
        m.apply_translation([0, 0, 0.10])
        insts.append(make_instance(f"bar{k}", m.vertices, m.faces, np.arange(len(m.faces)),
                                   np.full(len(m.faces), w)))
    real, calls = evaluation.hand_trial, []

    def spy(*args, **kwargs):
        calls.append(real(*args, **kwargs))
        return calls[-1]

    monkeypatch.setattr(evaluation, "hand_trial", spy)
    unit = pool_unit(insts, 0, "panda", seed=0,
                     settings=EvalSettings(grasps_per_instance=2, physics=True))
    out = TransferOutcomes.from_json_dict(unit["outcomes"])
    ran = out.attempted & ~out.collision
    outcome = np.array(unit["physics_outcome"], dtype=object)
    assert ran.sum() == len(calls) > 0
    np.testing.assert_array_equal(outcome != "", ran)
    assert sorted(outcome[ran]) == sorted(c.outcome for c in calls)
    np.testing.assert_array_equal(unit["physics"], outcome == "held")
    # a stable grasp of a 3 cm bar transfers to its 2.8 and 3.2 cm siblings and holds them
    assert (outcome[ran & out.force_closure] == "held").any()
