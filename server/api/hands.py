"""Registered robot hands and their joints."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import AUTH_RESPONSES, Robot, StoreDep
from server.api.models import ErrorOut, HandOut, hand_out

router = APIRouter(prefix="/hands", tags=["hands"], responses=AUTH_RESPONSES)


@router.get("", response_model=list[HandOut])
def list_hands(store: StoreDep, _: Robot) -> list[HandOut]:
    """The registered hands (built-in ones included) with joint names and preshape."""
    from planner.hands import BUILTIN_HANDS
    from server import pipeline

    pipeline.ensure_hands(store)
    return [hand_out(pipeline.load_hand(store, r.name), builtin=r.name in BUILTIN_HANDS)
            for r in store.list_hands()]


@router.get("/{name}", response_model=HandOut, responses={404: {"model": ErrorOut}})
def get_hand(name: str, store: StoreDep, _: Robot) -> HandOut:
    """One hand; its ``joint_names`` give the order of every ``joints`` list of the API."""
    from planner.hands import BUILTIN_HANDS
    from server import pipeline

    return hand_out(pipeline.load_hand(store, name), builtin=name in BUILTIN_HANDS)
