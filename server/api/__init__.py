"""The REST API under ``/api/v1``: one router per resource."""

from __future__ import annotations

from fastapi import APIRouter

API_PREFIX = "/api/v1"


def api_router() -> APIRouter:
    """All resource routers under ``/api/v1`` (built on call: nothing happens at import)."""
    from server.api import categories, hands, jobs, keys, objects, templates, transfer
    from server.api.deps import HeavySlot

    router = APIRouter(prefix=API_PREFIX)
    for module in (categories, hands, objects, templates, transfer, jobs, keys):
        # uploads and transfers: a bounded number at once (server.api.deps.heavy_slot)
        heavy = [HeavySlot] if module in (objects, transfer) else []
        router.include_router(module.router, dependencies=heavy)
    return router
