"""The bounds every door applies to sizes, counts and ids, in one place.

The REST models, the CLI's options, the UI's widgets and the job kinds'
``check_params`` (:mod:`server.templates`) read these numbers, so a value the
API refuses is refused the same way from the shell or the browser. Nothing is
imported here: the CLI reads it while building ``partgrasp --help``.
Server settings an operator may change (upload size, faces, running jobs)
are in :mod:`server.settings` instead.
"""

from __future__ import annotations

MAX_ID = 2**62
"""Largest id of a stored row (objects, grasps, jobs, keys, ...) a request may name; SQLite
integers end at 2**63 - 1, and a larger number cannot even be looked up."""
MAX_PAGE = 500
"""Most rows in one listing (``limit`` of a page)."""
MAX_KEY_LABEL = 200
"""Longest note stored with an API key (``keys create --label``, ``POST /keys``)."""

MAX_COUNT = 10_000
"""Upper limit of a count parameter without a tighter bound of its own (objects per category of
``dataset generate``, stable grasps of ``plan``)."""
MAX_PER_PART = 200
"""Most template candidates per part (each is planned and transferred to every instance)."""
MAX_EVALUATIONS = 500
"""Most Subplex evaluations per optimisation (``maxeval``)."""
MAX_GRASPS_PER_INSTANCE = 50
"""Most grasps planned per instance in an evaluation or a weight fit."""
MAX_OPT_INSTANCES = 100
"""Most instances the optimiser's objective uses per fold."""
MAX_BOUND_M = 0.1
"""Largest translation bound of the optimiser, metres (the default is 0.01)."""
MAX_SEED = 2**63 - 1
"""Largest seed: seeds are stored as SQLite integers (numpy wants them >= 0)."""
MAX_WORKERS = 64
"""Most worker processes of one job runner (each holds a planner and a physics client)."""
