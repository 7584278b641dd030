"""PartGrasp core: part-based grasp planning for familiar objects.

After Vahrenkamp et al., "Part-based Grasp Planning for Familiar Objects",
Humanoids 2016. This package is pure: it knows nothing of the server, the UI
or the database, and nothing heavy happens at import time.

Conventions written down once:
- Lengths are metres, angles radians.
- A pose is a float64 (4, 4) homogeneous matrix, a batch is (N, 4, 4).
- ``T_a_b`` maps coordinates in frame ``b`` to frame ``a``:
  ``p_a = T_a_b @ p_b``, and ``T_a_c = T_a_b @ T_b_c``.
"""
