"""``/health``: can the store be read and written, answered without waiting behind other work.

Two sources, combined on every call:

- a probe of the file (:func:`db.faults.probe`: header, schema, each table's
  first page, the write lock, the free disk space), run in a thread of its
  own (not the request thread pool, which heavy requests may fill) and given
  :data:`TIMEOUT_S` to answer;
- the faults that requests met (:class:`StoreHealth`, fed by the app's
  exception handlers): damage stays reported until the server restarts
  (it does not heal), a failed write (disk full, read-only) until a later
  write of the server's store succeeds.

Healthy: 200 ``{"status": "ok", ...}``; otherwise 503 with ``"status":
"unavailable"``, ``detail`` (the first reason) and ``problems`` (all of them).
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import threading
from dataclasses import dataclass

from db.faults import WRITE_FAULTS, Fault, probe

TIMEOUT_S = 2.0
"""How long ``/health`` waits for the probe before answering 503."""


@dataclass(frozen=True)
class _WriteFault:
    fault: Fault
    changes: int  # the store's own change count when the write failed


class StoreHealth:
    """Faults met by requests: damage (sticky) and the last failed write (until one succeeds).

    ``changes`` is the store's count of rows it changed (``Store.data_version()[0]``):
    a write fault is over once that count has grown, i.e. a later write succeeded.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._damage: str | None = None
        self._write: _WriteFault | None = None

    def record(self, fault: Fault, changes: int) -> None:
        """Remember a fault a request met (others than damage and write faults are ignored)."""
        with self._lock:
            if fault.kind == "damaged" and self._damage is None:
                self._damage = fault.message
            elif fault.kind in WRITE_FAULTS:
                self._write = _WriteFault(fault, changes)

    def faults(self, changes: int) -> list[Fault]:
        """The faults still standing when the store has changed ``changes`` rows."""
        with self._lock:
            if self._write is not None and changes > self._write.changes:
                self._write = None
            out = []
            if self._damage is not None:
                out.append(Fault("damaged", f"a request found the store damaged: {self._damage}"))
            if self._write is not None:
                out.append(Fault(self._write.fault.kind, "the last write failed and none "
                                 f"succeeded since: {self._write.fault.message}"))
            return out


class HealthCheck:
    """The ``/health`` answer for one app: probe in its own thread, plus the recorded faults."""

    def __init__(self, store_holder, settings) -> None:
        self._holder = store_holder
        self._settings = settings
        self.recorded = StoreHealth()
        self._pool: cf.ThreadPoolExecutor | None = None  # made on first use, after each close
        self._pool_lock = threading.Lock()

    def _thread(self) -> cf.ThreadPoolExecutor:
        with self._pool_lock:
            if self._pool is None:
                self._pool = cf.ThreadPoolExecutor(max_workers=1,
                                                   thread_name_prefix="partgrasp-health")
            return self._pool

    def _look(self) -> tuple[list[Fault], int | None, str]:
        store = self._holder()
        result = probe(store.path, min_free_bytes=self._settings.min_free_bytes)
        faults = list(result.faults) + self.recorded.faults(store.data_version()[0])
        return faults, result.schema_version, result.write_lock

    async def answer(self) -> tuple[int, dict]:
        """``(status code, JSON body)`` of ``/health`` (without the app's own fields)."""
        body: dict = {}
        try:
            faults, version, lock = await asyncio.wait_for(
                asyncio.get_running_loop().run_in_executor(self._thread(), self._look), TIMEOUT_S)
        except TimeoutError:
            faults, version, lock = [Fault("busy", f"the store did not answer within "
                                                   f"{TIMEOUT_S:g} s")], None, "unknown"
        body.update(schema_version=version, write_lock=lock)
        if not faults:
            return 200, {"status": "ok", **body}
        return 503, {"status": "unavailable", "detail": faults[0].message,
                     "problems": [{"kind": f.kind, "message": f.message} for f in faults], **body}

    def close(self) -> None:
        """Stop the probe's thread (the app's lifespan ends); a later call starts a new one."""
        with self._pool_lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
