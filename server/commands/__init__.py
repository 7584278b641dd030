"""The ``partgrasp`` commands, one module per area; :mod:`server.cli` assembles the parser.

Each module has ``cmd_*`` functions (parsed arguments in, exit status out) and
``add_parsers(sub)``, which adds its commands to the top-level subparsers.
:data:`MODULES` lists them in the order ``partgrasp --help`` shows them:

- :mod:`~server.commands.demo`: ``demo``, ``demo robot``
- :mod:`~server.commands.serve`: ``serve``, ``ui``, ``keys``
- :mod:`~server.commands.data`: ``dataset``, ``import``, ``db``, ``objects``
- :mod:`~server.commands.segmentation`: ``segment``
- :mod:`~server.commands.planning`: ``hands``, ``plan``, ``render``, ``quality``
- :mod:`~server.commands.templates`: ``templates``, ``evaluate``, ``weights``
- :mod:`~server.commands.jobs`: ``jobs`` (and running the three above as jobs)

:mod:`~server.commands.common` holds what they share. The modules import only
the standard library at load time; the work's modules are imported inside the
command functions, so that ``partgrasp --help`` answers at once.
"""

from __future__ import annotations

from server.commands import data, demo, jobs, planning, segmentation, serve, templates

MODULES = (demo, serve, data, segmentation, planning, templates, jobs)
"""The command modules, in the order of ``partgrasp --help``."""
