"""Robot hands: a URDF plus a small descriptor of how the hand grasps.

A hand descriptor is a JSON file next to (or pointing at) a URDF. It names

- the TCP frame, ``T_hand_tcp``: the pose of the tool centre point frame in the
  URDF's base link frame (``xyz`` in metres, ``rpy`` in radians, URDF order);
- the grasp centre point (GCP) as a point in the TCP frame: where the planner
  puts the estimated centre of the object part (paper, section III-A.3b);
- the approach direction in the TCP frame (unit vector, the direction in which
  the hand moves towards the object) and the hand axis that is aligned with a
  part's first principal axis (unit vector perpendicular to the approach);
- the preshape (open) joint values, by joint name;
- the fingers: each finger is one *actor* that closes on its own, driven by a
  parameter ``t >= 0`` in steps of ``step`` (rad for revolute, m for prismatic
  drivers; Simox closes in 0.02 rad steps). A joint of the finger takes the value
  ``preshape + direction * ratio * t`` (couplings such as the Barrett hand's
  distal joint at about a third of the proximal one), and ``links`` are the
  links that belong to the finger (a finger touches when one of them does);
- mimic joints that are not closed but follow another joint
  (``q_joint = ratio * q_follows``), such as the Barrett spread of finger 2.

Joint vectors everywhere (``Grasp.joints``, ``HandDescriptor.preshape``) are in
the order of :attr:`HandDescriptor.joint_names`: the URDF's movable joints in
file order. Transforms follow ``T_<to>_<from>``: ``p_to = T_to_from @ p_from``.

``BUILTIN_HANDS`` maps a name to the descriptor file of a shipped hand;
:func:`get_hand` loads one, :func:`load_hand` loads a user's own.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path
from typing import Any

import numpy as np

ASSETS = Path(__file__).resolve().parent / "hand_assets"
"""Directory of the shipped hand models (URDFs, meshes, descriptors)."""

BUILTIN_HANDS: dict[str, Path] = {
    "panda": ASSETS / "panda" / "panda.json",
    "barrett_bh8": ASSETS / "barrett_bh8" / "bh8.json",
}
"""Registered built-in hands: name -> descriptor JSON path."""


class HandDescriptorError(ValueError):
    """A hand descriptor or its URDF is malformed; the message says what and where."""


@dataclass(frozen=True)
class UrdfJoint:
    """One movable joint of a URDF.

    Attributes:
        name: joint name.
        type: ``"revolute"``, ``"continuous"`` or ``"prismatic"``.
        lower, upper: limits (rad or m); +-inf for continuous joints.
        parent, child: link names.
    """

    name: str
    type: str
    lower: float
    upper: float
    parent: str
    child: str


@dataclass(frozen=True)
class FingerJoint:
    """A joint driven by a finger: ``q = preshape + direction * ratio * t``."""

    joint: str
    direction: float
    ratio: float


@dataclass(frozen=True)
class Finger:
    """One closing actor.

    Attributes:
        name: finger name (unique in the hand).
        joints: the joints the finger drives, first one the driver.
        links: names of the links that belong to the finger.
        step: closing step of the parameter ``t`` (rad or m).
    """

    name: str
    joints: tuple[FingerJoint, ...]
    links: tuple[str, ...]
    step: float


@dataclass(frozen=True)
class Mimic:
    """A joint that follows another: ``q_joint = ratio * q_follows``."""

    joint: str
    follows: str
    ratio: float


@dataclass(frozen=True, eq=False)
class HandDescriptor:
    """A hand: URDF, grasp frames, preshape and closing rules (see module docstring).

    Attributes:
        name: registry name.
        urdf: absolute path of the URDF file (its mesh paths resolve relative to it).
        base_link: name of the URDF root link.
        T_hand_tcp: (4, 4) float64, TCP frame in the base-link frame.
        gcp_tcp: (3,) float64, grasp centre point in the TCP frame, metres.
        approach_tcp: (3,) float64 unit vector, approach direction in the TCP frame.
        principal_axis_tcp: (3,) float64 unit vector perpendicular to the approach,
            aligned with a part's first principal axis when that one is significant.
        joints: the URDF's movable joints in file order.
        preshape: (J,) float64, open joint values in :attr:`joint_names` order.
        fingers: the closing actors.
        mimic: joints that follow others.
        links: all link names of the URDF in file order (base link first).
        description, licence: free text for ``partgrasp hands list``.
        descriptor_path: the JSON file it came from (None if built in code).
    """

    name: str
    urdf: Path
    base_link: str
    T_hand_tcp: np.ndarray
    gcp_tcp: np.ndarray
    approach_tcp: np.ndarray
    principal_axis_tcp: np.ndarray
    joints: tuple[UrdfJoint, ...]
    preshape: np.ndarray
    fingers: tuple[Finger, ...]
    mimic: tuple[Mimic, ...]
    links: tuple[str, ...]
    description: str = ""
    licence: str = ""
    descriptor_path: Path | None = None

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, the order of every joint vector."""
        return tuple(j.name for j in self.joints)

    @property
    def finger_links(self) -> frozenset[str]:
        """Names of all links that belong to some finger."""
        return frozenset(link for f in self.fingers for link in f.links)

    @cached_property
    def _joint_positions(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.joint_names)}

    @cached_property
    def lower(self) -> np.ndarray:
        """(J,) float64 lower joint limits (rad or m)."""
        return np.array([j.lower for j in self.joints])

    @cached_property
    def upper(self) -> np.ndarray:
        """(J,) float64 upper joint limits (rad or m)."""
        return np.array([j.upper for j in self.joints])

    def joint_index(self, name: str) -> int:
        """Position of joint ``name`` in :attr:`joint_names`."""
        try:
            return self._joint_positions[name]
        except KeyError:
            raise KeyError(f"hand {self.name!r} has no movable joint {name!r}") from None

    def finger_joint_values(self, t: np.ndarray) -> np.ndarray:
        """Joint vector for finger closing parameters ``t``.

        Args:
            t: (n_fingers,) float, closing parameter of each finger (0 = preshape).

        Returns:
            (J,) float64 joint values (mimic joints applied), clipped to the limits.
        """
        t = np.asarray(t, dtype=np.float64).reshape(len(self.fingers))
        q = self.preshape.copy()
        for f, tf in zip(self.fingers, t, strict=True):
            for fj in f.joints:
                k = self.joint_index(fj.joint)
                q[k] = self.preshape[k] + fj.direction * fj.ratio * tf
        return self.clip(self.apply_mimic(q))

    def apply_mimic(self, q: np.ndarray) -> np.ndarray:
        """Copy of ``q`` (J,) with every mimic joint set from the joint it follows."""
        q = np.array(q, dtype=np.float64)
        for m in self.mimic:
            q[self.joint_index(m.joint)] = m.ratio * q[self.joint_index(m.follows)]
        return q

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` (J,) clipped to the URDF joint limits."""
        return np.clip(q, self.lower, self.upper)

    def finger_limits(self) -> np.ndarray:
        """(n_fingers,) float64: largest closing parameter before a driven joint hits a limit."""
        out = np.empty(len(self.fingers))
        for i, f in enumerate(self.fingers):
            t_max = math.inf
            for fj in f.joints:
                j = self.joints[self.joint_index(fj.joint)]
                q0 = self.preshape[self.joint_index(fj.joint)]
                rate = fj.direction * fj.ratio
                room = (j.upper - q0) if rate > 0 else (q0 - j.lower)
                t_max = min(t_max, room / abs(rate))
            out[i] = t_max
        return out


def _vec(data: dict, key: str, where: str, *, unit: bool = False) -> np.ndarray:
    if key not in data:
        raise HandDescriptorError(f"{where}: missing key {key!r}")
    try:
        v = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise HandDescriptorError(
            f"{where}: {key!r} must be 3 numbers, got {data[key]!r}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise HandDescriptorError(f"{where}: {key!r} must be 3 finite numbers, got {data[key]!r}")
    if unit:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise HandDescriptorError(f"{where}: {key!r} must be a non-zero direction")
        v = v / n
    return v


def pose_from_xyz_rpy(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """(4, 4) float64 pose from a translation and URDF roll-pitch-yaw (fixed axes x, y, z)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def parse_urdf(urdf: Path) -> tuple[str, tuple[str, ...], tuple[UrdfJoint, ...]]:
    """Base link, link names and movable joints of a URDF file.

    Raises:
        HandDescriptorError: unreadable XML, no links, or a kinematic tree without one root.
    """
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as err:
        raise HandDescriptorError(f"{urdf}: cannot read URDF: {err}") from None
    links = tuple(e.get("name", "") for e in root.findall("link"))
    if not links:
        raise HandDescriptorError(f"{urdf}: URDF has no <link>")
    children = set()
    joints = []
    for e in root.findall("joint"):
        name, jtype = e.get("name", ""), e.get("type", "")
        parent = e.find("parent")
        child = e.find("child")
        if parent is None or child is None:
            raise HandDescriptorError(f"{urdf}: joint {name!r} lacks <parent> or <child>")
        children.add(child.get("link"))
        if jtype in ("fixed", "floating", "planar"):
            continue
        if jtype not in ("revolute", "continuous", "prismatic"):
            raise HandDescriptorError(f"{urdf}: joint {name!r} has unknown type {jtype!r}")
        lim = e.find("limit")
        if jtype == "continuous":
            lo, hi = -math.inf, math.inf
        elif lim is None:
            raise HandDescriptorError(f"{urdf}: {jtype} joint {name!r} needs a <limit>")
        else:
            lo, hi = float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0))
        joints.append(UrdfJoint(name, jtype, lo, hi, parent.get("link", ""), child.get("link", "")))
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise HandDescriptorError(f"{urdf}: expected one root link, found {roots}")
    return roots[0], links, tuple(joints)


def hand_from_dict(data: dict[str, Any], *, base_dir: Path, urdf: Path | None = None,
                   source: Path | None = None) -> HandDescriptor:
    """Validate a descriptor dict and build the :class:`HandDescriptor`.

    Args:
        data: the parsed JSON descriptor (see module docstring).
        base_dir: directory a relative ``urdf`` entry resolves against.
        urdf: URDF path overriding ``data["urdf"]`` (``partgrasp hands add URDF``).
        source: descriptor file, for messages and :attr:`HandDescriptor.descriptor_path`.

    Raises:
        HandDescriptorError: with a message naming the file and the offending key.
    """
    where = str(source) if source else "hand descriptor"
    if not isinstance(data, dict):
        raise HandDescriptorError(f"{where}: top level must be a JSON object")
    for key in ("name", "T_hand_tcp", "gcp_tcp", "approach_tcp", "principal_axis_tcp",
                "preshape", "fingers"):
        if key not in data:
            raise HandDescriptorError(f"{where}: missing key {key!r}")
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise HandDescriptorError(f"{where}: 'name' must be a non-empty string")

    if urdf is None:
        if "urdf" not in data:
            raise HandDescriptorError(f"{where}: missing key 'urdf' (or pass the URDF path)")
        urdf = Path(data["urdf"])
        if not urdf.is_absolute():
            urdf = base_dir / urdf
    urdf = Path(urdf).resolve()
    if not urdf.is_file():
        raise HandDescriptorError(f"{where}: URDF file {urdf} does not exist")
    base_link, links, joints = parse_urdf(urdf)
    by_name = {j.name: j for j in joints}

    tcp = data["T_hand_tcp"]
    if not isinstance(tcp, dict):
        raise HandDescriptorError(f"{where}: 'T_hand_tcp' must be {{'xyz': [..], 'rpy': [..]}}")
    T_hand_tcp = pose_from_xyz_rpy(_vec(tcp, "xyz", f"{where}: T_hand_tcp"),
                                   _vec(tcp, "rpy", f"{where}: T_hand_tcp"))
    gcp = _vec(data, "gcp_tcp", where)
    approach = _vec(data, "approach_tcp", where, unit=True)
    axis = _vec(data, "principal_axis_tcp", where, unit=True)
    if abs(float(approach @ axis)) > 1e-6:
        raise HandDescriptorError(
            f"{where}: 'principal_axis_tcp' must be perpendicular to 'approach_tcp' "
            f"(dot = {float(approach @ axis):.3g})")

    pre = data["preshape"]
    if not isinstance(pre, dict):
        raise HandDescriptorError(f"{where}: 'preshape' must map joint names to values")
    unknown = sorted(set(pre) - set(by_name))
    if unknown:
        raise HandDescriptorError(
            f"{where}: preshape names joints not movable in {urdf.name}: {unknown} "
            f"(movable: {sorted(by_name)})")
    preshape = np.array([float(pre.get(j.name, 0.0)) for j in joints])
    for j, q in zip(joints, preshape, strict=True):
        if not (j.lower - 1e-9 <= q <= j.upper + 1e-9):
            raise HandDescriptorError(
                f"{where}: preshape {j.name} = {q} outside its limits [{j.lower}, {j.upper}]")

    mimic = []
    for i, m in enumerate(data.get("mimic", [])):
        try:
            mm = Mimic(str(m["joint"]), str(m["follows"]), float(m.get("ratio", 1.0)))
        except (KeyError, TypeError, ValueError):
            raise HandDescriptorError(
                f"{where}: mimic[{i}] needs 'joint', 'follows' and a numeric 'ratio'") from None
        for jn in (mm.joint, mm.follows):
            if jn not in by_name:
                raise HandDescriptorError(f"{where}: mimic[{i}] names unknown joint {jn!r}")
        mimic.append(mm)

    fingers = []
    if not isinstance(data["fingers"], list) or not data["fingers"]:
        raise HandDescriptorError(f"{where}: 'fingers' must be a non-empty list")
    driven: set[str] = set()
    for i, f in enumerate(data["fingers"]):
        fw = f"{where}: fingers[{i}]"
        if not isinstance(f, dict):
            raise HandDescriptorError(f"{fw} must be an object")
        for key in ("name", "joints", "links", "step"):
            if key not in f:
                raise HandDescriptorError(f"{fw}: missing key {key!r}")
        step = float(f["step"])
        if not (math.isfinite(step) and step > 0):
            raise HandDescriptorError(f"{fw}: 'step' must be > 0, got {f['step']!r}")
        fjs = []
        for k, fj in enumerate(f["joints"]):
            try:
                j = FingerJoint(str(fj["joint"]), float(fj.get("direction", 1.0)),
                                float(fj.get("ratio", 1.0)))
            except (KeyError, TypeError, ValueError):
                raise HandDescriptorError(f"{fw}.joints[{k}] needs 'joint' (and numeric "
                                          "'direction', 'ratio')") from None
            if j.joint not in by_name:
                raise HandDescriptorError(f"{fw}.joints[{k}]: unknown movable joint {j.joint!r}"
                                          f" (movable: {sorted(by_name)})")
            if j.direction not in (-1.0, 1.0) or j.ratio <= 0:
                raise HandDescriptorError(f"{fw}.joints[{k}]: direction must be +-1 and "
                                          "ratio > 0")
            if j.joint in driven:
                raise HandDescriptorError(f"{fw}.joints[{k}]: joint {j.joint!r} already driven")
            driven.add(j.joint)
            fjs.append(j)
        if not fjs:
            raise HandDescriptorError(f"{fw}: needs at least one joint")
        flinks = tuple(str(x) for x in f["links"])
        bad = [x for x in flinks if x not in links]
        if bad or not flinks:
            raise HandDescriptorError(f"{fw}: 'links' must name links of the URDF, bad: {bad}")
        fingers.append(Finger(str(f["name"]), tuple(fjs), flinks, step))
    if len({f.name for f in fingers}) != len(fingers):
        raise HandDescriptorError(f"{where}: finger names must be unique")
    if driven & {m.joint for m in mimic}:
        raise HandDescriptorError(f"{where}: a joint cannot be both driven and mimic")

    for arr in (T_hand_tcp, gcp, approach, axis, preshape):
        arr.flags.writeable = False
    return HandDescriptor(
        name=name, urdf=urdf, base_link=base_link, T_hand_tcp=T_hand_tcp, gcp_tcp=gcp,
        approach_tcp=approach, principal_axis_tcp=axis, joints=joints, preshape=preshape,
        fingers=tuple(fingers), mimic=tuple(mimic), links=links,
        description=str(data.get("description", "")), licence=str(data.get("licence", "")),
        descriptor_path=source)


def load_hand(descriptor_path: str | Path, *, urdf: str | Path | None = None) -> HandDescriptor:
    """Load and validate a hand descriptor JSON file.

    Args:
        descriptor_path: the JSON descriptor. A relative ``urdf`` entry in it
            resolves against the descriptor's directory.
        urdf: optional URDF path that replaces the descriptor's ``urdf`` entry.

    Raises:
        HandDescriptorError: unreadable file, invalid JSON or invalid content.
    """
    path = Path(descriptor_path).resolve()
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise HandDescriptorError(f"{path}: cannot read hand descriptor: {err}") from None
    except json.JSONDecodeError as err:
        raise HandDescriptorError(f"{path}: invalid JSON: {err}") from None
    return hand_from_dict(data, base_dir=path.parent, urdf=None if urdf is None else Path(urdf),
                          source=path)


@cache
def get_hand(name: str) -> HandDescriptor:
    """The built-in hand called ``name`` (see :data:`BUILTIN_HANDS`).

    Raises:
        KeyError: unknown name; the message lists the known ones.
    """
    try:
        path = BUILTIN_HANDS[name]
    except KeyError:
        raise KeyError(f"unknown hand {name!r} (built in: {', '.join(sorted(BUILTIN_HANDS))})"
                       ) from None
    return load_hand(path)
