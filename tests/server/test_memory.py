"""The memory of heavy requests goes back to the system once the last one has ended."""

from __future__ import annotations

import subprocess
import sys
import time

from server.api.deps import Slots
from server.memory import Trimmer
from tests.server.apiutil import box_ply

# 200 MB freed below a live block, so free() alone cannot shrink the heap: RSS in MB after
# allocating, after freeing, after server.memory.trim().
_HELD_THEN_TRIMMED = """
from pathlib import Path
from server import memory

def rss_mb():
    line = next(l for l in Path("/proc/self/status").read_text().splitlines()
                if l.startswith("VmRSS"))
    return int(line.split()[1]) // 1024

chunks = [bytearray(100_000) for _ in range(2000)]
pin = bytearray(100_000)
allocated = rss_mb()
del chunks
freed = rss_mb()
returned = memory.trim()
print(allocated, freed, rss_mb(), returned)
"""


def test_trim_returns_the_freed_heap_to_the_kernel():
    out = subprocess.run([sys.executable, "-c", _HELD_THEN_TRIMMED], capture_output=True,
                         text=True, check=True).stdout.split()
    allocated, freed, trimmed = (int(x) for x in out[:3])
    assert freed > allocated - 20  # glibc keeps what Python freed
    assert trimmed < freed - 150  # malloc_trim(0) gives it back
    assert out[3] == "True"


def test_slots_call_on_idle_when_the_last_taken_one_is_given_back():
    calls = []
    slots = Slots(2, on_idle=lambda: calls.append(slots.in_use))
    assert slots.take() and slots.take() and not slots.take()
    slots.give_back()
    assert calls == []  # one heavy request still runs
    slots.give_back()
    assert calls == [0]
    assert slots.take()
    slots.give_back()
    assert calls == [0, 0]


def test_trims_asked_for_while_one_runs_are_merged_into_one_more():
    trimmer = Trimmer()
    for _ in range(5):
        trimmer.request()
    deadline = time.monotonic() + 60
    while trimmer.running:  # until the background thread has finished
        assert time.monotonic() < deadline, "the trim thread ended"
        time.sleep(0.01)
    assert 1 <= trimmer.runs <= 2


def test_a_heavy_request_ends_with_a_trim(api):
    trimmer = api.client.app.state.trimmer
    assert trimmer.runs == 0
    files = {"file": ("box.ply", box_ply(), "application/octet-stream")}
    r = api.post("/api/v1/objects", "tutor", files=files, data={"category": "hammer"})
    assert r.status_code == 201
    deadline = time.monotonic() + 60
    while trimmer.runs == 0:
        assert time.monotonic() < deadline, "no trim after the upload"
        time.sleep(0.01)
    assert api.client.get("/api/v1/hands", headers=api.headers("robot")).status_code == 200
    assert trimmer.runs == 1  # a light request does not trim
