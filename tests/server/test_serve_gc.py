"""``server.serve.freeze_heap``: a serving process keeps its startup heap out of the collector."""

import gc
import sys

from server.serve import HOT_MODULES, freeze_heap


def test_freeze_heap_moves_the_live_heap_out_of_the_collector():
    tracked = len(gc.get_objects())
    try:
        freeze_heap()
        assert all(name in sys.modules for name in HOT_MODULES)
        assert gc.get_freeze_count() >= 0.9 * tracked
        assert len(gc.get_objects()) < 0.1 * tracked  # a full collection walks only these
    finally:
        gc.unfreeze()
    assert gc.get_freeze_count() == 0
