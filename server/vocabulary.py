"""Part vocabularies of the categories: add a part name, remove one that nothing uses.

The UI and the REST API both call these, so a name follows the same rule
(``planner.categories.check_name``) and a removal the same check whichever
door it comes through. Built-in part names (``planner.categories.CATEGORIES``)
cannot be removed: every start stores them again.
"""

from __future__ import annotations

from dataclasses import replace

from db import Store
from planner.categories import (
    CATEGORIES,
    FUNCTIONAL_LABELS,
    MAX_PARTS,
    PartSpec,
    check_name,
)


class PartNameInUse(Exception):
    """A part name that cannot be removed; ``uses`` counts what refers to it."""

    def __init__(self, message: str, uses: dict[str, int]) -> None:
        super().__init__(message)
        self.uses = uses


def add_part_name(store: Store, category: str, name: str, functional_label: str = "none"):
    """Add part ``name`` (default labels: ``functional_label``) to ``category``'s vocabulary.

    Returns the stored ``CategoryRow``; adding a name already there changes
    nothing. ``ValueError`` for a name against the rule, an unknown functional
    label or a vocabulary already holding :data:`~planner.categories.MAX_PARTS`
    names; ``NotFound`` for an unknown category.
    """
    check_name(name, "part name")
    if functional_label not in FUNCTIONAL_LABELS:
        raise ValueError(f"functional label must be one of {', '.join(FUNCTIONAL_LABELS)}")
    with store.transaction():
        cat = store.get_category(category)
        if name in cat.part_names:
            return cat
        if len(cat.parts) >= MAX_PARTS:
            raise ValueError(f"{category} already has {MAX_PARTS} part names, the most allowed")
        store.ensure_categories([replace(cat.to_category(),
                                         parts=(*cat.parts, PartSpec(name, functional_label)))])
        return store.get_category(category)


def remove_part_name(store: Store, category: str, name: str):
    """Remove part ``name`` from ``category``'s vocabulary; return the stored ``CategoryRow``.

    ``PartNameInUse`` if it is a built-in name or if any labelled part (of any
    stored segmentation, so undo stays possible), grasp, template or
    generated ground truth still uses it; ``NotFound`` for an unknown category
    or part name. Nothing changes unless the name is removed.
    """
    builtin = CATEGORIES.get(category)
    if builtin is not None and name in builtin.part_names:
        store.get_category(category)  # NotFound first for a category not stored
        raise PartNameInUse(f"{name!r} is a built-in part name of {category}", {"built_in": 1})
    uses = store.remove_category_part(category, name)
    if uses:
        what = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in uses.items())
        raise PartNameInUse(f"{name!r} is still used in {category} ({what}); "
                            "relabel those parts first", uses)
    return store.get_category(category)
