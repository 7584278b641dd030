"""Categories with their part vocabulary and functional labels."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import AUTH_RESPONSES, Robot, StoreDep
from server.api.models import CategoryOut, ErrorOut, category_out

router = APIRouter(prefix="/categories", tags=["categories"], responses=AUTH_RESPONSES)


@router.get("", response_model=list[CategoryOut])
async def list_categories(store: StoreDep, _: Robot) -> list[CategoryOut]:
    """All categories with their parts, default labels and the functional labels."""
    return [category_out(c) for c in store.list_categories()]


@router.get("/{name}", response_model=CategoryOut, responses={404: {"model": ErrorOut}})
async def get_category(name: str, store: StoreDep, _: Robot) -> CategoryOut:
    """One category with its part vocabulary."""
    return category_out(store.get_category(name))
