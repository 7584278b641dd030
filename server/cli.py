"""The ``partgrasp`` command line: the top-level parser and :func:`main`.

A thin layer: argument parsing, progress bars and messages live in
:mod:`server.commands` (one module per area), the work is done by
:mod:`server.pipeline` (store + core) and :mod:`planner`. Heavy modules are
imported inside the command functions so that ``partgrasp --help`` answers at
once.

Every command exits 0 on success, 2 on bad input (with a one-line message on
stderr, and nothing stored) and 1 on an unexpected failure; a store that cannot
be read or written (damaged, disk full, read-only, locked) is one line and 1.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from server import commands
from server.commands.common import UsageError
from server.commands.data import (
    cmd_dataset_generate,
    cmd_db_check,
    cmd_db_info,
    cmd_import,
    cmd_objects_list,
)
from server.commands.demo import cmd_demo, cmd_demo_robot
from server.commands.jobs import cmd_jobs_cancel, cmd_jobs_list, cmd_jobs_resume
from server.commands.planning import (
    cmd_hands_add,
    cmd_hands_list,
    cmd_plan,
    cmd_quality,
    cmd_render,
)
from server.commands.segmentation import cmd_segment
from server.commands.serve import cmd_keys_create, cmd_keys_list, cmd_keys_revoke, cmd_serve, cmd_ui
from server.commands.templates import (
    cmd_evaluate,
    cmd_templates_build,
    cmd_templates_list,
    cmd_weights_fit,
)

__all__ = [
    "UsageError", "build_parser", "main",
    "cmd_dataset_generate", "cmd_db_check", "cmd_db_info", "cmd_demo", "cmd_demo_robot",
    "cmd_evaluate", "cmd_hands_add", "cmd_hands_list", "cmd_import", "cmd_jobs_cancel",
    "cmd_jobs_list", "cmd_jobs_resume", "cmd_keys_create", "cmd_keys_list", "cmd_keys_revoke",
    "cmd_objects_list", "cmd_plan", "cmd_quality", "cmd_render", "cmd_segment", "cmd_serve",
    "cmd_templates_build", "cmd_templates_list", "cmd_ui", "cmd_weights_fit",
]
"""The command functions stay importable from here, as they were before the split."""


def build_parser() -> argparse.ArgumentParser:
    """The whole ``partgrasp`` parser; ``args.func(args)`` runs the chosen command."""
    parser = argparse.ArgumentParser(
        prog="partgrasp",
        description=(
            "Part-based grasp planning for familiar objects (after Vahrenkamp et al., "
            "Humanoids 2016). Data lives in $PARTGRASP_HOME (default "
            "~/.local/share/partgrasp)."
        ),
    )
    parser.add_argument(
        "--home", metavar="DIR", default=None,
        help="data folder (overrides $PARTGRASP_HOME; default ~/.local/share/partgrasp)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in commands.MODULES:
        module.add_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``partgrasp`` with ``argv`` (default: ``sys.argv[1:]``); the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"partgrasp: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # user-facing errors from the layers below
        if _is_user_error(exc):
            print(f"partgrasp: error: {_message(exc)}", file=sys.stderr)
            return 2
        line = _store_fault(exc)
        if line is not None:
            print(f"partgrasp: error: {line}", file=sys.stderr)
            return 1
        raise


def _is_user_error(exc: Exception) -> bool:
    from server.pipeline import USER_ERRORS

    return isinstance(exc, USER_ERRORS)


def _store_fault(exc: Exception) -> str | None:
    """One line for a damaged, full, read-only or locked store (exit 1); None for other errors."""
    from db.faults import StoreDamaged, classify

    fault = classify(exc)
    if fault is None:
        return None
    if isinstance(exc, StoreDamaged):  # its message names the file or the row
        return f"{fault.message} (partgrasp db check lists the damage)"
    return {
        "damaged": "the store cannot be read: {} (partgrasp db check lists the damage)",
        "full": "the store cannot be written: {} (free some disk space)",
        "readonly": "the store cannot be written: {} (check the data folder's permissions)",
        "io": "the store could not be read or written: {}",
        "busy": "the store is locked by another process: {} (try again)",
    }.get(fault.kind, "the store failed: {}").format(fault.message)


def _message(exc: Exception) -> str:
    # KeyError wraps its message in quotes; the others print as they are.
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


if __name__ == "__main__":
    sys.exit(main())
