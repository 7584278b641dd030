"""Dependencies shared by the routers: the store, the settings and the callers' roles."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from db import Store
from server.auth import Principal, require
from server.settings import Settings


async def get_store(request: Request) -> Store:
    """The app's store (opened on first use; one connection shared behind its lock)."""
    return request.app.state.store()


async def get_settings(request: Request) -> Settings:
    """The settings the app was created with."""
    return request.app.state.settings


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
Robot = Annotated[Principal, Depends(require("robot"))]
Tutor = Annotated[Principal, Depends(require("tutor"))]
Admin = Annotated[Principal, Depends(require("admin"))]

AUTH_RESPONSES = {
    401: {"description": "no valid API key (send X-API-Key)"},
    403: {"description": "the key's role is too low for this route"},
}


class PayloadTooLarge(Exception):
    """A request body or upload above ``Settings.max_upload_bytes`` (413)."""


class Unavailable(Exception):
    """A feature whose module is not installed in this build (503)."""
