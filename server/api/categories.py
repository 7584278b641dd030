"""Categories with their part vocabulary and functional labels."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Response

from server.api.deps import AUTH_RESPONSES, Admin, Robot, StoreDep
from server.api.models import CategoryOut, ErrorOut, category_out
from server.vocabulary import PartNameInUse, remove_part_name

router = APIRouter(prefix="/categories", tags=["categories"], responses=AUTH_RESPONSES)


@router.get("", response_model=list[CategoryOut])
async def list_categories(store: StoreDep, _: Robot) -> list[CategoryOut]:
    """All categories with their parts, default labels and the functional labels."""
    return [category_out(c) for c in store.list_categories()]


@router.get("/{name}", response_model=CategoryOut, responses={404: {"model": ErrorOut}})
async def get_category(name: str, store: StoreDep, _: Robot) -> CategoryOut:
    """One category with its part vocabulary."""
    return category_out(store.get_category(name))


@router.delete("/{name}/parts/{part}", status_code=204, response_class=Response,
               responses={404: {"model": ErrorOut}, 409: {"model": ErrorOut}})
def delete_part_name(name: str, part: Annotated[str, Path(description=(
                         "part name (any stored one, also names stored before the name rule)"))],
                     store: StoreDep, _: Admin) -> Response:
    """Remove a part name no part, grasp or template uses (409 if one does, or if built in)."""
    try:
        remove_part_name(store, name, part)
    except PartNameInUse as err:
        raise HTTPException(status_code=409, detail=str(err)) from None
    return Response(status_code=204)
