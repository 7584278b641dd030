"""Who a browser tab is: the API key it logged in with, checked against the store.

The UI uses the REST API's keys (``partgrasp keys create --role
robot|tutor|admin``, only their hashes stored) and roles: a ``robot`` key
sees the read-only views, a ``tutor`` key also labels, corrects
segmentations and runs jobs, an ``admin`` key may also remove part names.
:class:`Access` is made at login; every view handler that changes anything is
wrapped in :func:`requires`, which looks the key up again (a revoked key
stops working at its next action) before it lets the handler run.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass

from db import Store
from server.auth import ROLE_RANK, authenticate, hash_key

log = logging.getLogger(__name__)

MAX_KEY_LENGTH = 256
"""Longest key text looked up (keys are 46 characters)."""


@dataclass(frozen=True)
class Access:
    """The key a client logged in with: its id and role, and its hash to look it up again."""

    store: Store
    key_id: int
    role: str
    key_hash: str

    @classmethod
    def login(cls, store: Store, key: str) -> Access | None:
        """The access of a presented key, or None if it is missing, unknown or revoked."""
        key = (key or "").strip()
        if len(key) > MAX_KEY_LENGTH:
            return None
        principal = authenticate(store, key)
        if principal is None:
            return None
        return cls(store, int(principal.key_id), principal.role, hash_key(key))

    def allows(self, role: str) -> bool:
        """Whether the key, as stored now (not revoked), may do what ``role`` may."""
        row = self.store.find_api_key(self.key_hash)
        return row is not None and not row.revoked and ROLE_RANK[row.role] >= ROLE_RANK[role]

    def refusal(self, role: str) -> str | None:
        """None if :meth:`allows` ``role``, else the sentence that tells the user why not."""
        if self.allows(role):
            return None
        return (f"This needs a {role} key; you logged in with a {self.role} key"
                + (" that has been revoked since." if ROLE_RANK[self.role] >= ROLE_RANK[role]
                   else ".") + " Nothing was changed.")


def requires(role: str) -> Callable[[Callable], Callable]:
    """Decorate a view method that changes something: it runs only if ``self.access`` allows
    ``role`` now; otherwise ``self.refuse(message)`` answers (and is returned).

    The decorated method carries ``required_role`` (tests list the guarded handlers).
    """
    if role not in ROLE_RANK:
        raise ValueError(f"unknown role {role!r}")

    def wrap(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def checked(self, *args, **kwargs):
            message = self.access.refusal(role)
            if message is not None:
                log.warning("key %s (%s) refused: %s needs %s", self.access.key_id,
                            self.access.role, fn.__qualname__, role)
                return self.refuse(message)
            return fn(self, *args, **kwargs)

        checked.required_role = role
        return checked

    return wrap
