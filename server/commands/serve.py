"""The servers and their keys: ``serve``, ``ui``, ``keys create|list|revoke``."""

from __future__ import annotations

import argparse
import logging
import sys

from server.commands.common import (
    Subparsers,
    UsageError,
    bounded,
    command,
    group,
    open_store,
    settings,
)
from server.limits import MAX_ID


def add_serve_options(p: argparse.ArgumentParser) -> None:
    """``--host``, ``--api-port``, ``--ui-host``, ``--ui-port``, ``--skip-db-check``: how
    ``serve`` (and ``demo``) listen. An option not given leaves its ``PARTGRASP_*`` setting in
    force."""
    p.add_argument("--host", default=None,
                   help="interface the REST API binds (default $PARTGRASP_HOST, else 127.0.0.1; "
                        "the UI has --ui-host)")
    p.add_argument("--api-port", type=int, default=None,
                   help="REST API port (default $PARTGRASP_API_PORT, else 8000)")
    p.add_argument("--ui-host", default=None,
                   help="interface the labelling UI binds (default $PARTGRASP_UI_HOST, else "
                        "127.0.0.1)")
    p.add_argument("--ui-port", type=int, default=None,
                   help="labelling UI port (default $PARTGRASP_UI_PORT, else 8080)")
    p.add_argument("--skip-db-check", action="store_true",
                   help="serve even if the store fails PRAGMA quick_check (checked by default; "
                        "PARTGRASP_CHECK_DB=false also skips it)")


def server_settings(args: argparse.Namespace):
    """``server.settings.Settings`` from the environment, with the serve options given on top."""
    for flag, port in (("--api-port", args.api_port), ("--ui-port", args.ui_port)):
        if port is not None and not 0 <= port <= 65535:
            raise UsageError(f"{flag} must be between 0 and 65535 (0 = any free port)")
    given = {"host": args.host, "api_port": args.api_port, "ui_host": args.ui_host,
             "ui_port": args.ui_port}
    overrides = {k: v for k, v in given.items() if v is not None}
    if getattr(args, "skip_db_check", False):
        overrides["check_db"] = False
    return settings(args, **overrides)


def cmd_serve(args: argparse.Namespace) -> int:
    from server import serve

    settings = server_settings(args)
    logging.getLogger("server.serve").setLevel(logging.INFO)  # the addresses, always
    serve.serve(settings)
    return 0


def cmd_ui(args: argparse.Namespace) -> int:
    import threading

    from annotator.app import start_annotator

    if not 0 <= args.port <= 65535:
        raise UsageError("--port must be between 0 and 65535 (0 = any free port)")
    limits = settings(args)  # the jobs limit of the UI's Jobs view
    with open_store(args) as store:  # creates the folder and the schema on first use
        path = store.path
    handle = start_annotator(path, host=args.ui_host, port=args.port, settings=limits)
    print(f"annotator UI at {handle.url} (store {path}); log in with an API key "
          "(partgrasp keys create --role tutor); Ctrl-C stops it", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()
    return 0


def cmd_keys_create(args: argparse.Namespace) -> int:
    from server import auth

    with open_store(args) as store:
        key_id, key = auth.create_key(store, args.role, label=args.label)
    print(key)
    print(f"key {key_id} ({args.role}) made; it is shown only now, store it safely. "
          "Send it in the X-API-Key header.", file=sys.stderr)
    return 0


def cmd_keys_list(args: argparse.Namespace) -> int:
    import datetime

    with open_store(args) as store:
        rows = store.list_api_keys()
    if not rows:
        print("no API keys (make one: partgrasp keys create --role robot)")
        return 0
    print(f"{'id':>4}  {'role':<6} {'created (UTC)':<19}  {'state':<8} label")
    for r in rows:
        when = datetime.datetime.fromtimestamp(r.created_at, datetime.UTC)
        state = "revoked" if r.revoked else "active"
        print(f"{r.id:>4}  {r.role:<6} {when:%Y-%m-%d %H:%M:%S}  {state:<8} {r.label}")
    return 0


def cmd_keys_revoke(args: argparse.Namespace) -> int:
    bounded(args.id, "ID", 1, MAX_ID)
    with open_store(args) as store:
        store.revoke_api_key(args.id)
    print(f"revoked key {args.id}")
    return 0


def add_parsers(sub: Subparsers) -> None:
    """``serve``, ``ui``, ``keys create|list|revoke``."""
    p = command(
        sub, "serve", cmd_serve, help="serve the REST API and the labelling UI",
        description=(
            "Start the REST API (uvicorn; docs at /docs) and the labelling UI (viser) in one "
            "process, log their addresses, and stop cleanly on Ctrl-C. Settings also come from "
            "PARTGRASP_* environment variables (see server/settings.py)."
        ),
    )
    add_serve_options(p)

    p = command(
        sub, "ui", cmd_ui,
        help="start the browser UI alone (tutors label parts, researchers inspect grasps)",
        description=(
            "Start the viser annotator UI over the store: label and correct parts, compare "
            "instances of a category, inspect grasps, templates and transfer results, see the "
            "evaluation figures and start or cancel jobs. The page asks for an API key (see "
            "keys create): robot keys see, tutor keys also label and run jobs, admin keys also "
            "remove part names. If the port is busy the next free one is used; the real "
            "address is printed."
        ),
    )
    p.add_argument("--ui-host", "--host", dest="ui_host", default="127.0.0.1",
                   help="address the UI listens on (default 127.0.0.1; --host is the same)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 = any free)")

    ksub = group(sub, "keys", help="API keys for the REST API (robot, tutor, admin)")
    c = command(
        ksub, "create", cmd_keys_create,
        help="make a key and print it once (only its hash is stored)",
        description="robot: read and transfer; tutor: also label and start jobs; "
                    "admin: also keys and deletes.")
    c.add_argument("--role", required=True, choices=("robot", "tutor", "admin"))
    c.add_argument("--label", default="", help="a note on who uses the key")
    command(ksub, "list", cmd_keys_list, help="the keys (ids, roles, labels; never the keys)")
    c = command(ksub, "revoke", cmd_keys_revoke, help="revoke a key by id")
    c.add_argument("id", type=int, metavar="ID")
