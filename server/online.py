"""Online grasp transfer from a point cloud (paper, section III-B and IV-B), over the store.

:func:`transfer_from_cloud` is the robot's request: perceive the cloud
(:mod:`planner.perception`), match the object's segments to its category's
parts with statistics learned from the labelled training meshes
(:mod:`planner.matching`), build the object's surface from the matched segments
(:mod:`planner.surfaces`), take the templates of the wanted parts ordered by T,
map them into the robot's frame through the matched part frames,

    ``T_robot_tcp = T_robot_part @ T_part_tcp``,

verify them in that order on the surface and check the verified ones for
reachability and collisions with the Panda arm (:mod:`planner.feasibility`)
until one is feasible: that one is chosen (:func:`server.transfer.answer_on_surface`,
the service every online answer uses). Verified grasps are returned first,
ranked, with their verdicts.

The category statistics live in the store as an evaluation row of kind
``part_statistics`` (:data:`STATS_KIND`, ``metrics`` =
:meth:`planner.matching.CategoryStats.to_json_dict`), learned on first use from
the category's labelled objects, like the templates they are used with.

Failures are answers, not exceptions: :attr:`OnlineResult.failure` is one of
:data:`FAILURES` with a one-line message.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from db import Store
from planner import categories

log = logging.getLogger(__name__)

STATS_KIND = "part_statistics"
"""Evaluation kind under which a category's part statistics are stored."""

FAILURES = ("perception", "matching", "no_templates", "no_feasible_grasp", "no_verified_grasp")
"""Why a transfer found no grasp to execute (``""`` when one was found):
``no_verified_grasp`` when no template, adapted template or planned grasp holds the
object's surface, ``no_feasible_grasp`` when the arm reaches none of those that do."""

SURFACES = ("primitives", "hulls")
"""Surfaces of a cloud grasps can be verified on (:mod:`planner.surfaces`)."""

CLOUD_SURFACE = "primitives"
"""The surface a cloud's grasps are verified on by default: the most faithful of
:data:`SURFACES` measured against the true meshes (``python -m bench.verify_surface``:
on 25 novel objects, 86.5 % of 690 template poses got the true mesh's verdict on the
primitives, 84.6 % on the hulls; the first pose verified was right 22 and 18 times)."""

HANDOVER_TASK = "handover"

RETREATS = (0.0, 0.004, 0.008)
"""How far (m) a grasp may be backed off along its approach to clear the table: a
parallel jaw grasping a flat-lying handle at its axis would put its fingertips in
the table, a few millimetres higher it still closes on the handle."""


@dataclass(frozen=True, eq=False)
class RankedGrasp:
    """A grasp in the robot's frame, with its verification and feasibility verdicts.

    ``T_robot_tcp``: (4, 4) TCP pose, robot frame (the checked flip if checked);
    ``rotation``: rad about the object axis the template was turned by (round parts);
    ``feasible``: None when not checked; ``reason``: why not feasible.
    ``q_grasp``, ``q_pregrasp``: (7,) arm joints when feasible.
    ``source``: ``template``, ``adapted`` or ``planned`` (:data:`planner.verify.SOURCES`;
    a planned grasp has no ``template_id`` and no ``transferability``);
    ``verdict``: the :class:`planner.verify.Verdict` on the object's surface (None: not
    verified).
    """

    rank: int
    template_id: int | None
    part: str
    transferability: float | None
    T_robot_tcp: np.ndarray
    rotation: float = 0.0
    feasible: bool | None = None
    reason: str = ""
    q_grasp: np.ndarray | None = None
    q_pregrasp: np.ndarray | None = None
    source: str = "template"
    verdict: object = None

    @property
    def verified(self) -> bool | None:
        """Whether it holds the object's surface (None: not verified)."""
        return None if self.verdict is None else self.verdict.verified

    def to_json_dict(self) -> dict:
        v = self.verdict
        return {"rank": self.rank, "template_id": self.template_id, "part": self.part,
                "transferability": self.transferability,
                "T_robot_tcp": self.T_robot_tcp.tolist(), "rotation": self.rotation,
                "feasible": self.feasible,
                "reason": self.reason,
                "q_grasp": None if self.q_grasp is None else self.q_grasp.tolist(),
                "q_pregrasp": None if self.q_pregrasp is None else self.q_pregrasp.tolist(),
                "source": self.source, "verified": self.verified,
                "verification": None if v is None else {
                    "reason": v.reason, "collision": v.collision,
                    "force_closure": v.force_closure, "epsilon": v.epsilon,
                    "part_touch": v.part_touch, "fingers": v.fingers}}


@dataclass(frozen=True, eq=False)
class OnlineResult:
    """The answer to one cloud.

    Attributes:
        category, task, hand: the request.
        failure: ``""`` or one of :data:`FAILURES`; ``message`` explains it.
        scene: the :class:`planner.perception.Scene` (None if perception failed).
        object_index: which perceived object was matched (-1 if none).
        match: the :class:`planner.matching.Match` (None if none).
        grasps: ranked grasps, verified first (checked ones carry their verdicts).
        chosen: index into ``grasps`` of the first verified, feasible one, or -1.
        seconds: wall time per stage.
        surface: the kind of surface the grasps were verified on
            (:data:`SURFACES`; None if not verified).
        too_wide: part -> why the hand cannot close across it.
    """

    category: str
    task: str | None
    hand: str
    failure: str
    message: str
    scene: object = None
    object_index: int = -1
    match: object = None
    grasps: tuple[RankedGrasp, ...] = ()
    chosen: int = -1
    seconds: dict[str, float] = field(default_factory=dict)
    surface: str | None = None
    too_wide: dict[str, str] = field(default_factory=dict)

    @property
    def grasp(self) -> RankedGrasp | None:
        """The chosen grasp, or None."""
        return self.grasps[self.chosen] if self.chosen >= 0 else None

    def to_json_dict(self) -> dict:
        m = self.match
        return {
            "category": self.category, "task": self.task, "hand": self.hand,
            "failure": self.failure, "message": self.message, "chosen": self.chosen,
            "grasps": [g.to_json_dict() for g in self.grasps],
            "parts": [] if m is None else [
                {"part": p.part, "T_robot_part": p.T_robot_part.tolist(),
                 "segments": list(p.segments), "n_points": int(len(p.points)),
                 "z_score": p.z_score} for p in m.parts.values()],
            "T_robot_obj": None if m is None else m.T_robot_obj.tolist(),
            "hypothesis": None if m is None else m.hypothesis,
            "primitives": [] if self.scene is None or self.object_index < 0 else [
                pr.to_json_dict() for pr in self.scene.objects[self.object_index].primitives],
            "seconds": dict(self.seconds),
            "verification_surface": self.surface, "too_wide": dict(self.too_wide),
        }


# -- statistics ---------------------------------------------------------------------------


def _labelled_meshes(store: Store, category: str) -> list[tuple]:
    """(vertices, faces, face_part, names) of the category's labelled objects."""
    out = []
    for obj in store.list_objects(category):
        vertices, faces = store.object_mesh(obj.id)
        if obj.gt_face_part is not None and obj.gt_part_names is not None:
            out.append((vertices, faces, np.asarray(obj.gt_face_part), obj.gt_part_names))
            continue
        seg = store.current_segmentation(obj.id)
        if obj.status != "needs_review" and seg is not None and store.list_parts(seg.id):
            fp, names = store.face_parts(seg.id)
            out.append((vertices, faces, fp, names))
    return out


def learn_part_statistics(store: Store, category: str, *, seed: int = 0):
    """Learn a category's part statistics from its labelled objects and store them.

    Returns the :class:`planner.matching.CategoryStats`.
    """
    from planner.matching import learn_statistics

    categories.get(category)
    meshes = _labelled_meshes(store, category)
    stats = learn_statistics(category, meshes, seed=seed)
    store.add_evaluation(STATS_KIND, stats.to_json_dict(), category=category,
                         params={"seed": seed, "objects": len(meshes)})
    log.info("learned %s part statistics from %d meshes", category, len(meshes))
    return stats


def part_statistics(store: Store, category: str):
    """The latest stored statistics of ``category``, learned and stored if there are none."""
    from planner.matching import CategoryStats

    rows = store.list_evaluations(kind=STATS_KIND, category=category)
    if rows:
        return CategoryStats.from_json_dict(rows[-1].metrics)
    return learn_part_statistics(store, category)


# -- transfer -----------------------------------------------------------------------------


def wanted_parts(category: str, task: str | None, parts: list[str] | None = None) -> list[str]:
    """Parts to grasp: the requested ones (default all) that are not grasp-prohibited
    and, for a handover, not the handle (the receiver needs it)."""
    cat = categories.get(category)
    names = list(cat.part_names) if parts is None else list(dict.fromkeys(parts))
    for n in names:
        cat.part(n)
    out = []
    for n in names:
        spec = cat.part(n)
        if spec.grasp_prohibited:
            continue
        if task == HANDOVER_TASK and spec.functional_label == "handle":
            continue
        out.append(n)
    return out


def transfer_from_cloud(store: Store, points: np.ndarray, normals: np.ndarray | None = None,
                        *, category: str, task: str | None = None, hand: str = "panda",
                        parts: list[str] | None = None, viewpoint: np.ndarray | None = None,
                        up: np.ndarray | None = None, max_grasps: int = 10,
                        check: bool = True, max_checks: int = 50, rotations: int = 12,
                        arm=None, seed: int = 0, include_unverified: bool = False,
                        verify: bool = True, surface: str = CLOUD_SURFACE) -> OnlineResult:
    """Grasps for the object in a cloud, in the robot's frame, verified ones first, the
    first verified and feasible one chosen.

    Args:
        store: the store with the category's templates (and labelled objects).
        points: (N, 3) float, robot frame, metres (NaN points are dropped).
        normals: optional (N, 3) normals.
        category: the object's category; task: the task (filters templates).
        hand: hand name; feasibility is checked for the ``panda`` hand on the
            Panda arm only.
        parts: restrict to these parts (default: all allowed for the task).
        viewpoint: (3,) sensor position, robot frame (orients estimated normals).
        up: (3,) up direction, robot frame (orients the support plane).
        max_grasps: grasps in the answer (verified ones; the chosen one is always kept).
        check: run IK and collision checks of the arm (else grasps are only verified
            and ranked, none chosen).
        max_checks: offer at most this many grasps to the full arm check (IK and
            collisions of each of its flips and table retreats).
        rotations: a template on a round part (:attr:`planner.matching.PartStats.round`)
            is also tried turned about the object axis in ``rotations`` steps: the
            part looks the same, and which way a lying handle is turned is not
            observable. Templates as stored come first (best T first), then each
            turn, smallest first.
        arm: a :class:`planner.feasibility.ArmModel` to reuse (made if None).
        include_unverified: also return the grasps that failed verification (after
            the verified ones, with their verdicts).
        verify: False skips verification (grasps ranked by T and checked on the arm
            only, as before verification existed).
        surface: which surface of the cloud grasps are verified on (:data:`SURFACES`).

    Returns:
        :class:`OnlineResult`. Raises ``ValueError``/``KeyError`` only for a bad
        request (unknown category, part or hand), never for a bad cloud.
    """
    from planner import feasibility, matching, perception
    from planner.surfaces import cloud_surface
    from server import pipeline
    from server.transfer import answer_on_surface

    categories.get(category)
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {SURFACES}, not {surface!r}")
    hand_d = pipeline.load_hand(store, hand)
    if check and hand_d.name != "panda":
        raise ValueError(f"feasibility is checked with the Panda arm and its hand only, not "
                         f"{hand_d.name!r} (pass check=False to only rank the grasps)")
    want = wanted_parts(category, task, parts)
    t0 = time.perf_counter()
    sec: dict[str, float] = {}
    base = dict(category=category, task=task, hand=hand_d.name)
    try:
        scene = perception.perceive(points, normals, viewpoint=viewpoint, up_hint=up,
                                    seed=seed)
    except perception.CloudError as exc:
        return OnlineResult(**base, failure="perception", message=str(exc),
                            seconds={"perception": time.perf_counter() - t0})
    sec["perception"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    stats = part_statistics(store, category)
    match, obj_index, errors = None, -1, []
    for i, obj in enumerate(scene.objects):
        try:
            match = matching.match_parts(obj, scene.plane, stats)
            obj_index = i
            break
        except matching.MatchError as exc:
            errors.append(str(exc))
    sec["matching"] = time.perf_counter() - t1
    if match is None:
        return OnlineResult(**base, failure="matching", message="; ".join(errors[:2]),
                            scene=scene, seconds=sec)
    found = [p for p in want if p in match.parts]
    base.update(scene=scene, object_index=obj_index, match=match)
    if not found:
        return OnlineResult(**base, failure="matching",
                            message=f"none of the wanted parts {want} is visible (found "
                                    f"{sorted(match.parts)})", seconds=sec)
    if not any(store.query_templates(category=category, part=p, task=task, hand=hand_d.name,
                                     limit=1) for p in found):
        return OnlineResult(**base, failure="no_templates",
                            message=f"no templates of {category} parts {found} for hand "
                                    f"{hand_d.name} (task {task}): run partgrasp templates build "
                                    f"--category {category}", seconds=sec)
    t2 = time.perf_counter()
    perceived = scene.objects[obj_index]
    round_parts = [p.part for p in stats.parts if p.round]
    obj_surface = cloud_surface(perceived.points, match.segment if match.segment is not None
                                else perceived.segment, match.segment_part, match.T_robot_obj,
                                categories.get(category).part_names, round_parts,
                                kind=surface) if verify else None
    sec["surface"] = time.perf_counter() - t2
    frames = {p: match.parts[p].T_robot_part for p in found}
    own = check and arm is None
    arm = feasibility.ArmModel(T_hand_tcp=hand_d.T_hand_tcp) if own else arm
    budget = [max_checks]
    try:
        accept = None
        if check:
            target = perceived.points
            arm.set_scene(scene.scene_points, target, (scene.plane.normal, scene.plane.offset))

            def accept(T: np.ndarray):
                if budget[0] <= 0:
                    return False, "not_checked", T, None
                first, checked = feasibility.first_feasible(
                    arm, T[None], (T[:3, :3] @ hand_d.approach_tcp)[None], flips=(0.0, np.pi),
                    retreats=RETREATS, limit=budget[0], seed=seed)
                budget[0] -= 1
                res = checked[0] if checked else None
                if res is None:
                    return False, "not_checked", T, None
                return res.ok, res.reason, res.T_robot_tcp, res

        ans = answer_on_surface(store, obj_surface, frames, category=category, hand=hand_d,
                                task=task, max_grasps=max_grasps,
                                include_unverified=include_unverified, verify=verify,
                                round_parts=round_parts, turns=rotations,
                                axis=match.T_robot_obj[:3, 2], accept=accept, seed=seed)
    finally:
        if own:
            arm.close()
    sec.update(ans.seconds)
    sec["verification_and_feasibility"] = time.perf_counter() - t2 - sec["surface"]
    grasps = tuple(_ranked(g) for g in ans.grasps)
    out = dict(base, grasps=grasps, seconds=sec, surface=ans.surface, too_wide=ans.too_wide)
    if not check:
        return OnlineResult(**out, failure="", message=f"{ans.n_verified} verified, not checked "
                            "on the arm" if verify else "ranked, not checked")
    if ans.chosen >= 0:
        return OnlineResult(**out, failure="", chosen=ans.chosen,
                            message=f"grasp {ans.chosen + 1} of {len(grasps)} is verified and "
                                    "feasible" if verify else
                                    f"grasp {ans.chosen + 1} of {len(grasps)} is feasible")
    if verify and ans.n_verified == 0:
        wide = "; ".join(f"{p}: {why}" for p, why in ans.too_wide.items())
        return OnlineResult(**out, failure="no_verified_grasp",
                            message=f"none of {ans.checks} grasps holds the object's "
                                    f"{ans.surface} surface ({ans.adapted} templates adapted, "
                                    f"{ans.planned} grasps planned)" + (f"; {wide}" if wide
                                                                        else ""))
    reasons: dict[str, int] = {}
    for g in grasps:
        if g.feasible is False:
            reasons[g.reason] = reasons.get(g.reason, 0) + 1
    return OnlineResult(**out, failure="no_feasible_grasp",
                        message=f"none of {sum(reasons.values())} grasps is feasible "
                                f"({reasons})")


def _ranked(g) -> RankedGrasp:
    """A :class:`server.transfer.AnswerGrasp` (robot frame) as a :class:`RankedGrasp`."""
    f = g.feasibility
    ok = g.feasible is True
    return RankedGrasp(g.rank, g.template_id, g.part, g.transferability,
                       g.T_obj_tcp if f is None else f.T_robot_tcp, g.rotation, g.feasible,
                       g.feasibility_reason, f.q_grasp if ok else None,
                       f.q_pregrasp if ok else None, g.source, g.verdict)


# -- the simulated robot ------------------------------------------------------------------

TRIAL_OUTCOMES = ("success", "perception", "matching", "no_templates", "no_feasible_grasp",
                  "slipped", "no_verified_grasp", "collision")
"""How a simulated trial ends: success (held, :mod:`planner.dynamics`), or the stage that
failed: one of :data:`FAILURES`, ``collision`` (the open hand at the chosen grasp reaches
into the true object) or ``slipped`` (not held)."""

NOVEL_SEED_BASE = 1_000_003
"""Data-set seeds of novel objects start here (skipping any seed the store holds)."""


@dataclass(frozen=True, eq=False)
class TrialResult:
    """One simulated pick: the novel object, the outcome and what was chosen.

    ``outcome`` is one of :data:`TRIAL_OUTCOMES`; ``lift`` how far the object's
    centre of mass rose after the fingers closed (m); ``frame_error`` the distance (m) between the
    chosen part's estimated frame origin and the true one; ``execution`` the
    :class:`planner.dynamics.GraspTrial` of the chosen grasp (None if none was
    executed).
    """

    category: str
    index: int
    dataset_seed: int
    outcome: str
    message: str
    part: str | None = None
    template_id: int | None = None
    rank: int | None = None
    source: str | None = None
    lift: float = 0.0
    frame_error: float | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    online: OnlineResult | None = None
    execution: object = None


def novel_seed(store: Store) -> int:
    """A data-set seed no stored object was generated with (so its meshes are novel)."""
    used = {int(o.params.get("dataset_seed", -1)) for o in store.list_objects()
            if isinstance(o.params, dict)}
    s = NOVEL_SEED_BASE
    while s in used:
        s += 1
    return s


def ensure_templates(store: Store, category: str, hand: str = "panda", *, per_part: int = 30,
                     say=None) -> int:
    """Make sure the category has templates for ``hand``; build them if not.

    Builds what is missing with the template services (:mod:`server.templates`,
    run in this process): the generated training objects if the category has
    none, then a ``templates_build`` job. Returns the number of templates.
    """
    from server import jobs, pipeline

    say = say or log.info
    have = store.query_templates(category=category, hand=hand, limit=1)
    if have:
        return len(store.query_templates(category=category, hand=hand, limit=100_000))
    if not store.list_objects(category):
        from planner.dataset import generate_dataset

        n = categories.get(category).default_count
        say(f"no {category} objects in the store: generating {n} training objects (seed 0)")
        pipeline.store_generated(store, generate_dataset({category: n}, seed=0))
    say(f"no {category} templates for {hand}: building them ({per_part} candidates per part; "
        "this takes a few minutes)")
    job_id = jobs.create_job(store.path, "templates_build",
                             {"category": category, "hand": hand, "per_part": per_part})
    status = jobs.run_job(store.path, job_id, settings=jobs.JobSettings(workers=0))
    if status["status"] != "done":
        raise ValueError(f"building {category} templates failed: {status.get('error')}")
    return int(status["result"]["templates"])


def run_trial(store: Store, category: str, index: int, *, dataset_seed: int,
              task: str | None = None, hand: str = "panda", parts: list[str] | None = None,
              sim_params=None, on_result=None, verify: bool = True) -> TrialResult:
    """One simulated pick of novel object ``index`` of ``category`` (data-set seed
    ``dataset_seed``): drop it on the table, capture the depth cloud, transfer, and
    execute the chosen grasp by the protocol of :mod:`planner.dynamics` (a collision
    check of the open hand with the true mesh, then close, lift, shake, hold).

    ``on_result(scene, capture, online)`` is called before execution (the viewer);
    ``verify=False`` chooses by T and the arm alone (as before verification).
    """
    from planner import feasibility
    from planner.dataset import generate_object
    from planner.robot_sim import PARAMS, RobotScene
    from server import pipeline

    t0 = time.perf_counter()
    obj = generate_object(category, index, dataset_seed)
    rng = np.random.default_rng([dataset_seed, index, 7])
    hand_d = pipeline.load_hand(store, hand)
    with RobotScene(params=sim_params or PARAMS) as scene, \
            feasibility.ArmModel(T_hand_tcp=hand_d.T_hand_tcp) as arm:
        T_world_obj = scene.add_object(obj.vertices, obj.faces, rng=rng)
        cap = scene.capture(rng)
        t1 = time.perf_counter()
        res = transfer_from_cloud(store, cap.points, category=category, task=task, hand=hand,
                                  parts=parts, viewpoint=cap.viewpoint,
                                  up=np.array([0.0, 0.0, 1.0]), arm=arm, seed=index,
                                  verify=verify)
        sec = {"setup": t1 - t0, "online": time.perf_counter() - t1}
        if on_result is not None:
            on_result(scene, cap, res)
        base = dict(category=category, index=index, dataset_seed=dataset_seed, online=res)
        if res.failure:
            return TrialResult(**base, outcome=res.failure, message=res.message, seconds=sec)
        g = res.grasp
        err = _frame_error(obj, T_world_obj, res.match.parts[g.part].T_robot_part, g.part)
        t2 = time.perf_counter()
        plan = feasibility.Feasibility(True, "", g.q_grasp, g.q_pregrasp, g.T_robot_tcp, 0.0)
        out = scene.execute(plan, arm)
        sec["execute"] = time.perf_counter() - t2
    outcome = {"held": "success", "collision": "collision", "slipped": "slipped"}[out.outcome]
    if out.outcome == "collision":
        msg = f"the open hand reaches {1000 * out.penetration:.1f} mm into the object"
    else:
        msg = (f"{'held' if out.held else 'not held'}: slipped {100 * out.slip:.1f} cm, turned "
               f"{np.degrees(out.rotation):.0f} deg, {100 * out.lift:.1f} cm up, "
               f"{out.contacts} finger contacts")
    return TrialResult(**base, outcome=outcome, message=msg, part=g.part,
                       template_id=g.template_id, rank=g.rank, source=g.source, lift=out.lift,
                       frame_error=err, seconds=sec, execution=out)


def _frame_error(obj, T_world_obj: np.ndarray, T_robot_part: np.ndarray, part: str) -> float:
    """Distance (m) of the estimated part origin from the true part frame origin."""
    from planner.grasp_planner import part_frame

    k = obj.part_names.index(part)
    T_obj_part = part_frame(obj.vertices, obj.faces, np.flatnonzero(obj.face_part == k))
    return float(np.linalg.norm((T_world_obj @ T_obj_part)[:3, 3] - T_robot_part[:3, 3]))


def summarize_trials(results: list[TrialResult]) -> dict:
    """Per category: trials, successes, rate and the failure breakdown."""
    out: dict[str, dict] = {}
    for r in results:
        row = out.setdefault(r.category, {"trials": 0, **dict.fromkeys(TRIAL_OUTCOMES, 0)})
        row["trials"] += 1
        row[r.outcome] += 1
    for row in out.values():
        row["success_rate"] = row["success"] / row["trials"] if row["trials"] else 0.0
    return out


# -- the browser view ---------------------------------------------------------------------


def show_trial(server, capture, result: OnlineResult, *, hand=None, prefix: str = "/trial") -> None:
    """Draw a trial in a ``viser.ViserServer``: the perceived cloud, the fitted primitives,
    the matched parts (coloured points and frames) and the chosen grasp's hand.

    Scene nodes live under ``prefix`` and are replaced on the next call.
    """
    from planner.geometry import quat_wxyz_from_xyzw, quat_xyzw_from_matrix

    def wxyz(R):
        return quat_wxyz_from_xyzw(quat_xyzw_from_matrix(np.asarray(R)))

    sc = server.scene
    try:
        sc.remove_by_name(prefix)
    except Exception:  # noqa: BLE001 - nothing drawn yet
        pass
    pts = np.asarray(capture.points, dtype=np.float32)
    step = max(1, len(pts) // 60_000)
    sc.add_point_cloud(f"{prefix}/cloud", pts[::step], (150, 150, 150), point_size=0.002)
    if result.scene is None or result.object_index < 0:
        return
    obj = result.scene.objects[result.object_index]
    palette = np.array([(230, 90, 60), (60, 160, 230), (90, 200, 90), (230, 200, 60),
                        (170, 90, 220), (240, 140, 200)], dtype=np.uint8)
    for k, pr in enumerate(obj.primitives):
        col = tuple(int(c) for c in palette[k % len(palette)])
        name = f"{prefix}/primitives/{k}_{pr.kind}"
        if pr.kind == "cylinder":
            R = np.column_stack([pr.axes[:, 1], pr.axes[:, 2], pr.axes[:, 0]])
            sc.add_cylinder(name, radius=float(pr.size[1] / 2), height=float(pr.size[0]),
                            color=col, opacity=0.35, wxyz=wxyz(R), position=pr.center)
        elif pr.kind == "sphere":
            sc.add_icosphere(name, radius=float(pr.size[0] / 2), color=col, opacity=0.35,
                             position=pr.center)
        else:
            sc.add_box(name, color=col, dimensions=tuple(pr.size), opacity=0.35,
                       wxyz=wxyz(pr.axes), position=pr.center)
    m = result.match
    if m is not None:
        for k, (name, part) in enumerate(m.parts.items()):
            col = tuple(int(c) for c in palette[(k + 3) % len(palette)])
            sc.add_point_cloud(f"{prefix}/parts/{name}/points", part.points.astype(np.float32),
                               col, point_size=0.003)
            sc.add_frame(f"{prefix}/parts/{name}/frame", axes_length=0.05, axes_radius=0.002,
                         wxyz=wxyz(part.T_robot_part[:3, :3]), position=part.T_robot_part[:3, 3])
            sc.add_label(f"{prefix}/parts/{name}/frame/label", name)
    g = result.grasp
    if g is not None and hand is not None:
        from planner.hand_mesh import hand_mesh

        sc.add_mesh_trimesh(f"{prefix}/grasp", hand_mesh(hand), wxyz=wxyz(g.T_robot_tcp[:3, :3]),
                            position=g.T_robot_tcp[:3, 3])
