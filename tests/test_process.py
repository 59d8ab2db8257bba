"""The services' process-level helpers that the control loops rely on."""

from __future__ import annotations

import gc

from irl.services.process import GcPauses


def test_the_frozen_heap_is_left_out_of_later_collections_and_each_is_timed() -> None:
    pauses = GcPauses().freeze()
    try:
        assert gc.get_freeze_count() > 1000  # the modules imported so far
        for _ in range(3):  # garbage that only the collector frees: a cycle
            a: list = []
            a.append(a)
            del a
            gc.collect()
        assert pauses.count >= 3 and pauses.longest > 0.0
        assert str(pauses).startswith(f"{pauses.count} garbage collections")
    finally:
        gc.callbacks.remove(pauses._on_gc)
        gc.unfreeze()
