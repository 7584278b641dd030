"""Object categories, their part vocabularies and default functional labels.

Functional labels follow the handover guidelines cited by the paper
(action, attention, handle, container parts, and a grasp-prohibited
attribute). Every category has a canonical frame, shared by the generator,
the segmentation's part mapping and the grasp templates:

- ``+z`` is the object's long (tools) or up (mug, spray bottle) axis,
- the origin lies on that axis at the bottom / butt end (z = 0 is the end of
  a tool's handle, the base of a mug or bottle),
- ``+x`` points to the feature that breaks the symmetry about z: a hammer's
  striking face, a mug's handle, a spray bottle's nozzle.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

FUNCTIONAL_LABELS = ("action", "attention", "handle", "container", "none")
"""Functional part labels a tutor may assign (``none`` = no special function)."""

TASKS = ("handover", "use", "pour", "store")
"""Tasks that the built-in categories know about; tutors may add others."""

NAME_MAX_LENGTH = 64
"""Longest name of a category, part, task or hand."""
NAME_PATTERN = r"^[A-Za-z0-9_.\-]+$"
"""Characters a name may hold: letters, digits, ``_``, ``.`` and ``-`` (no spaces, no markup)."""
MAX_PARTS = 64
"""Most part names in a category's vocabulary (and parts in one labelling)."""

_NAME_RE = re.compile(NAME_PATTERN)


def check_name(name: object, what: str = "name") -> str:
    """``name`` if it follows the name rule (:data:`NAME_PATTERN`, 1 to :data:`NAME_MAX_LENGTH`
    characters), else ``ValueError`` saying why. The REST models and the UI both use this rule.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"give the {what}")
    if len(name) > NAME_MAX_LENGTH:
        raise ValueError(f"the {what} is {len(name)} characters long; at most "
                         f"{NAME_MAX_LENGTH} are allowed")
    if not _NAME_RE.fullmatch(name):  # fullmatch: "$" alone lets a final newline through
        raise ValueError(f"the {what} may hold only letters, digits, '_', '.' and '-'")
    return name


@dataclass(frozen=True)
class PartSpec:
    """One named part of a category with its default labels."""

    name: str
    functional_label: str
    grasp_prohibited: bool = False
    tasks: tuple[str, ...] = ()


@dataclass(frozen=True)
class Category:
    """An object category: its parts, default dataset size and plausible size.

    ``length_m`` is the range of the extent along the canonical ``z`` axis.
    """

    name: str
    parts: tuple[PartSpec, ...]
    default_count: int
    length_m: tuple[float, float]
    description: str

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    def part(self, name: str) -> PartSpec:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"category {self.name!r} has no part {name!r}")


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in (
        Category(
            "hammer",
            (
                PartSpec("head", "action", tasks=("use", "handover")),
                PartSpec("handle", "handle", tasks=("use", "handover")),
            ),
            default_count=20,
            length_m=(0.25, 0.40),
            description="handle along +z from z=0, head at the top, striking face towards +x",
        ),
        Category(
            "screwdriver",
            (
                PartSpec("shaft", "action", tasks=("handover",)),
                PartSpec("handle", "handle", tasks=("use",)),
            ),
            default_count=18,
            length_m=(0.15, 0.32),
            description="handle butt at z=0, shaft and tip towards +z",
        ),
        Category(
            "flashlight",
            (
                PartSpec("head", "attention", tasks=("handover",)),
                PartSpec("body", "handle", tasks=("use", "handover")),
            ),
            default_count=15,
            length_m=(0.12, 0.35),
            description="tail cap at z=0, lens head towards +z",
        ),
        Category(
            "spray_bottle",
            (
                PartSpec("trigger_head", "action", tasks=("use",)),
                PartSpec("bottle", "container", tasks=("handover", "use")),
            ),
            default_count=5,
            length_m=(0.18, 0.32),
            description="base at z=0, trigger head on top, nozzle towards +x",
        ),
        Category(
            "mug",
            (
                PartSpec("body", "container", tasks=("handover", "pour")),
                PartSpec("handle", "handle", tasks=("use", "pour")),
            ),
            default_count=10,
            length_m=(0.07, 0.13),
            description="base at z=0, opening towards +z, handle towards +x",
        ),
    )
}


def get(name: str) -> Category:
    """Return the category called ``name``, or raise ``KeyError`` listing the known ones."""
    try:
        return CATEGORIES[name]
    except KeyError:
        known = ", ".join(sorted(CATEGORIES))
        raise KeyError(f"unknown category {name!r} (known: {known})") from None
