"""API keys with roles: ``robot`` < ``tutor`` < ``admin``.

A key is 32 random bytes (``secrets.token_urlsafe``) with a ``pg_`` prefix,
shown once when it is made; the store keeps only its SHA-256 (the key has
256 bits of entropy, so a fast unsalted hash cannot be brute-forced, and the
server finds a key by its hash in one indexed lookup). Clients send the key
in the ``X-API-Key`` header.

- ``robot``: read (categories, hands, objects, templates) and transfer;
- ``tutor``: also upload objects, save labels, start and cancel jobs;
- ``admin``: also manage keys and delete objects.

A request without a key, or with an unknown or revoked one, gets 401; a
valid key whose role is too low for the route gets 403.
"""

from __future__ import annotations

import hashlib
import secrets
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from fastapi import HTTPException, Request, Security
from fastapi.security import APIKeyHeader

from db.rows import API_ROLES
from server.limits import MAX_KEY_LABEL

HEADER = "X-API-Key"
KEY_PREFIX = "pg_"
ROLE_RANK = {role: rank for rank, role in enumerate(API_ROLES)}
"""robot 0 < tutor 1 < admin 2 (``db.rows.API_ROLES`` is in that order)."""
NO_KEY = f"missing or invalid API key: send a valid key in the {HEADER} header"
"""The 401 message."""


@dataclass(frozen=True)
class Principal:
    """Who is calling: the key's id (None when auth is off) and role."""

    key_id: int | None
    role: str

    def allows(self, role: str) -> bool:
        """Whether this caller may do what ``role`` may."""
        return ROLE_RANK[self.role] >= ROLE_RANK[role]


def hash_key(key: str) -> str:
    """Hex SHA-256 of a presented key (what the store keeps)."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def new_key() -> str:
    """A fresh random key, e.g. ``pg_3q...`` (43 url-safe characters after the prefix)."""
    return KEY_PREFIX + secrets.token_urlsafe(32)


def create_key(store, role: str, *, label: str = "") -> tuple[int, str]:
    """Make a key of ``role``, store its hash; return ``(key id, key)``.

    The key itself is not stored anywhere: show it to the user once.
    ``ValueError`` for an unknown role or a label over :data:`server.limits.MAX_KEY_LABEL`
    characters (the REST model's bound, here for the CLI).
    """
    if role not in ROLE_RANK:
        raise ValueError(f"role must be one of {', '.join(API_ROLES)}, got {role!r}")
    if len(label) > MAX_KEY_LABEL:
        raise ValueError(f"the key's label is {len(label)} characters long; at most "
                         f"{MAX_KEY_LABEL} are allowed")
    key = new_key()
    key_id = store.add_api_key(hash_key(key), role, label=label)
    return key_id, key


def authenticate(store, key: str | None) -> Principal | None:
    """The principal of a presented key, or None if it is missing, unknown or revoked."""
    if not key:
        return None
    row = store.find_api_key(hash_key(key))
    if row is None or row.revoked:
        return None
    return Principal(row.id, row.role)


def require(role: str) -> Callable[..., Awaitable[Principal]]:
    """A FastAPI dependency admitting callers whose key has at least ``role``.

    Use as ``Annotated[Principal, Depends(require("tutor"))]``.
    """
    if role not in ROLE_RANK:
        raise ValueError(f"unknown role {role!r}")
    scheme = APIKeyHeader(name=HEADER, auto_error=False, description=(
        "API key made with `partgrasp keys create --role robot|tutor|admin`"))

    async def dependency(request: Request, key: str | None = Security(scheme)) -> Principal:
        settings = request.app.state.settings
        if not settings.auth:
            return Principal(None, "admin")
        principal = authenticate(request.app.state.store(), key)
        if principal is None:
            raise HTTPException(
                status_code=401,
                detail=NO_KEY,
                headers={"WWW-Authenticate": HEADER},
            )
        if not principal.allows(role):
            raise HTTPException(
                status_code=403,
                detail=f"this needs a {role} key; yours is a {principal.role} key",
            )
        return principal

    dependency.__name__ = f"require_{role}"
    return dependency
