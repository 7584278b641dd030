"""API keys (admin only): make one (shown once), list them, revoke one."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response

from server.api.deps import AUTH_RESPONSES, Admin, StoreDep
from server.api.models import ErrorOut, KeyIn, KeyOut, NewKeyOut, key_out
from server.auth import create_key
from server.limits import MAX_ID

router = APIRouter(prefix="/keys", tags=["keys"], responses=AUTH_RESPONSES)

KeyId = Annotated[int, Path(ge=1, le=MAX_ID, description="key id")]


@router.get("", response_model=list[KeyOut])
def list_keys(store: StoreDep, _: Admin) -> list[KeyOut]:
    """All keys (their records; the keys themselves are not stored)."""
    return [key_out(k) for k in store.list_api_keys()]


@router.post("", response_model=NewKeyOut, status_code=201)
def make_key(body: KeyIn, store: StoreDep, _: Admin) -> NewKeyOut:
    """Make a key of a role; the response is the only time the key is shown."""
    key_id, key = create_key(store, body.role, label=body.label)
    row = next(k for k in store.list_api_keys() if k.id == key_id)
    return NewKeyOut(**key_out(row).model_dump(), key=key)


@router.delete("/{key_id}", status_code=204, response_class=Response,
               responses={404: {"model": ErrorOut}})
def revoke_key(key_id: KeyId, store: StoreDep, _: Admin) -> Response:
    """Revoke a key: requests with it get 401 from now on."""
    store.revoke_api_key(key_id)
    return Response(status_code=204)
