"""What the command modules share: the usage error, parser helpers, progress bars, the store.

Nothing heavy is imported here: ``partgrasp --help`` builds every parser.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from server.limits import MAX_WORKERS

if TYPE_CHECKING:
    from db.store import Store
    from server.settings import Settings

Subparsers = argparse._SubParsersAction
"""What ``ArgumentParser.add_subparsers`` returns: each module adds its commands to one."""

Command = Callable[[argparse.Namespace], int]
"""A command function: the parsed arguments in, the exit status out."""


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


# -- parsers ------------------------------------------------------------------


def command(sub: Subparsers, name: str, func: Command, *, help: str,
            description: str | None = None) -> argparse.ArgumentParser:
    """Add the (sub)command ``name`` that runs ``func``; its parser, for the options."""
    p = sub.add_parser(name, help=help, description=description)
    p.set_defaults(func=func)
    return p


def group(sub: Subparsers, name: str, *, help: str) -> Subparsers:
    """Add the command ``name`` that only holds actions (``partgrasp NAME ACTION``).

    Returns the subparsers to add the actions to; the chosen one lands in
    ``args.<name>_command``.
    """
    p = sub.add_parser(name, help=help)
    return p.add_subparsers(dest=f"{name}_command", metavar="ACTION", required=True)


def add_object_option(p: argparse.ArgumentParser, *, required: bool = True,
                      help: str = "object id or name") -> None:
    """``--object ID``: a stored object by id or name (see ``pipeline.resolve_object``)."""
    p.add_argument("--object", required=required, metavar="ID", help=help)


def non_negative_int(text: str) -> int:
    """An argparse ``type``: an integer >= 0 (argparse reports anything else as a usage error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def worker_count(text: str) -> int:
    """An argparse ``type``: worker processes, 0 to :data:`server.limits.MAX_WORKERS`."""
    value = non_negative_int(text)
    if value > MAX_WORKERS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_WORKERS}, got {value}")
    return value


# -- checks: the API's rules for what the options give ----------------------------


def checked_name(value: str | None, option: str, what: str) -> str | None:
    """``value`` (None: the option was not given) if it follows the API's name rule
    (``planner.categories.check_name``), else a usage error naming ``option``."""
    if value is None:
        return None
    from planner.categories import check_name

    try:
        return check_name(value, what)
    except ValueError as exc:
        raise UsageError(f"{option}: {exc}") from None


def checked_category(value: str | None, option: str = "--category") -> str | None:
    """``value`` (None: not given) if it names a category, else a usage error listing them."""
    if checked_name(value, option, "category name") is None:
        return None
    from planner import categories

    if value not in categories.CATEGORIES:
        known = ", ".join(categories.CATEGORIES)
        raise UsageError(f"{option}: unknown category {value!r} (known: {known})")
    return value


def bounded(value: int, option: str, lo: int, hi: int) -> int:
    """``value`` if it lies in ``lo..hi`` (bounds of :mod:`server.limits`), else a usage error
    naming ``option`` (the number quoted short: it may have thousands of digits)."""
    if not lo <= value <= hi:
        shown = str(value) if len(str(value)) <= 24 else f"{str(value)[:20]}..."
        raise UsageError(f"{option} must be between {lo} and {hi}, got {shown}")
    return value


def add_json_option(p: argparse.ArgumentParser, *, help: str, metavar: str = "OUT") -> None:
    """``--json OUT``: where to write the command's result as JSON (default: nowhere)."""
    p.add_argument("--json", metavar=metavar, default=None, help=help)


def add_units_option(p: argparse.ArgumentParser, *, help: str) -> None:
    """``--units``: the length unit of a mesh file, converted to metres on reading."""
    p.add_argument("--units", choices=("mm", "cm", "m"), default="m", help=help)


# -- running ------------------------------------------------------------------


def progress_bar(total: int, desc: str) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A tqdm bar on stderr driven by ``progress(done, total)`` callbacks; (update, close)."""
    from tqdm import tqdm

    # disable=None: a bar on a terminal, nothing in logs and pipes
    bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=None)

    def update(done: int, total_now: int) -> None:
        bar.total = total_now
        bar.n = done
        bar.refresh()

    return update, bar.close


def open_store(args: argparse.Namespace) -> Store:
    """The store in ``--home`` (or ``$PARTGRASP_HOME``), created on first use."""
    from db.store import open_store as open_home

    return open_home(args.home)


def settings(args: argparse.Namespace, **overrides) -> Settings:
    """``server.settings.Settings`` from the environment with ``--home`` and ``overrides`` on
    top (the limits every door applies, e.g. ``max_running_jobs``); a bad ``PARTGRASP_*``
    variable is a usage error naming it."""
    from pydantic import ValidationError

    from server.settings import Settings

    if getattr(args, "home", None) is not None:
        overrides["home"] = Path(args.home)
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        name = "PARTGRASP_" + "_".join(str(p) for p in err["loc"]).upper()
        raise UsageError(f"{name}: {err['msg']} (got {err.get('input')!r})") from None


def write_json(path: str, payload: dict) -> None:
    """Write ``payload`` as compact JSON to ``path``, making its folder."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=None, separators=(",", ":")))
