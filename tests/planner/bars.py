"""A round bar meshed in rings along its axis, for tests that label parts by height."""

from __future__ import annotations

import numpy as np
import trimesh


def ringed_bar(*, length: float = 0.3, radius: float = 0.015, rows: int = 150,
               sections: int = 32) -> trimesh.Trimesh:
    """A closed cylinder along +z from 0 to ``length`` (metres), ``rows`` rings of faces high.

    Faces are short along z (``length / rows``), so a band of heights selects a
    ring of faces: a part whose extent is known.
    """
    z = np.linspace(0.0, length, rows + 1)
    profile = np.column_stack([np.r_[0.0, np.full(len(z), radius), 0.0], np.r_[0.0, z, length]])
    return trimesh.creation.revolve(profile, sections=sections)
