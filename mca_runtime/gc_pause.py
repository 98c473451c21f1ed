"""Pausing Python's automatic (cyclic) garbage collector for a stretch of work."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["paused_gc"]


@contextmanager
def paused_gc() -> Iterator[None]:
    """No automatic garbage collection inside the block; the previous setting is restored.

    For work where collections at arbitrary moments cost more than they free: the 100 Hz
    runner (a collection runs inside whatever step allocates at the wrong moment) and bulk
    decoding of recordings (millions of small objects, no reference cycles). Explicit
    ``gc.collect()`` calls still work inside the block.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
