"""Giving the memory of heavy requests back to the system (glibc's ``malloc_trim``).

A cloud or mesh transfer allocates a few hundred MB (the parsed JSON, numpy
arrays of the cloud and its segments, trimesh and pybullet objects) from the
request threads. When it ends Python frees it, but glibc keeps the freed
pages in its arenas for reuse, so after a burst the server's RSS stays at its
peak (bounded by ``PARTGRASP_MAX_HEAVY_REQUESTS``, but not returned).
``malloc_trim(0)`` hands the free pages of every arena back to the kernel.
:class:`Trimmer` calls it in a thread of its own whenever the last heavy
request has ended, so neither the event loop nor the next request waits for
it. On a C library without ``malloc_trim`` (musl, macOS) it does nothing.

Lowering ``MALLOC_ARENA_MAX`` was measured too and kept nothing: the figures
are in the README's "Security and reliability" table.
"""

from __future__ import annotations

import ctypes
import logging
import threading
from functools import cache

log = logging.getLogger(__name__)


@cache
def _malloc_trim():
    """glibc's ``malloc_trim`` as a ctypes function, or None on another C library."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def trim() -> bool:
    """Return the C heap's free pages to the kernel now; whether any were returned."""
    fn = _malloc_trim()
    return bool(fn(0)) if fn is not None else False


class Trimmer:
    """Runs :func:`trim` in a background thread on :meth:`request`; requests made while a
    trim runs are merged into one more run, so a burst costs at most two trims."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._running = False
        self._again = False
        self.runs = 0
        """Trims done (read by the tests)."""

    @property
    def running(self) -> bool:
        """Whether a trim runs now (or is about to)."""
        with self._lock:
            return self._running

    def request(self) -> None:
        """Ask for a trim soon; returns at once."""
        with self._lock:
            if self._running:
                self._again = True
                return
            self._running = True
        threading.Thread(target=self._run, name="partgrasp-malloc-trim", daemon=True).start()

    def _run(self) -> None:
        while True:
            try:
                trim()
            except Exception:  # never let a failed trim take a server thread down
                log.debug("malloc_trim failed", exc_info=True)
            with self._lock:
                self.runs += 1
                if not self._again:
                    self._running = False
                    return
                self._again = False
