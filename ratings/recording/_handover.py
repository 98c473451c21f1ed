"""Handing a large result from a worker process to its parent through shared memory.

A read recording is ~20 MB of arrays. Sent back through the pool's pipe, the worker waits
until the parent's result thread has read it all — which needs the parent's GIL, busy
decoding — about 80 ms per trial (``benchmarks/reader_bench.py``). Instead the worker
pickles the result with its large buffers out of band (pickle protocol 5) into one shared
memory block and sends only the small rest; the parent copies the buffers out, unpickles
and frees the block (or, after an error, :func:`discard_unpacked` frees it).

Shared memory is used on POSIX systems only (a block outlives its creator's handle there)
and only while ``/dev/shm`` has room for it with a margin (containers often give it
64 MB); otherwise the value goes through the pipe as before.
"""

from __future__ import annotations

import os
import pickle
import shutil
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from multiprocessing import resource_tracker, shared_memory
from typing import Any

import numpy as np

__all__ = ["Packed", "discard_unpacked", "pack", "run_packed", "unpack"]

Packed = tuple[bytes, str | None, list[int]]
"""The pickle without its buffers, the shared memory block's name and the buffer sizes."""


def pack(value: Any) -> Packed:
    """Pickle ``value`` with its buffers in a new shared memory block (the caller unpacks)."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps(value, protocol=5, buffer_callback=buffers.append)
    views = [b.raw() for b in buffers]
    sizes = [v.nbytes for v in views]
    if not sizes:
        return data, None, []
    if not _room_for(sum(sizes)):
        return pickle.dumps(value, protocol=5), None, []  # in band, through the pipe
    block = shared_memory.SharedMemory(create=True, size=max(sum(sizes), 1))
    # The parent frees the block: this process's resource tracker must not (Python < 3.13
    # registers every block it creates, and would unlink it again at exit, with a warning).
    resource_tracker.unregister(block._name, "shared_memory")
    try:
        at = 0
        for view in views:
            block.buf[at : at + view.nbytes] = view
            at += view.nbytes
        return data, block.name, sizes
    finally:
        block.close()


def unpack(packed: Packed) -> Any:
    """Rebuild the value from :func:`pack`'s result and free its shared memory block."""
    data, name, sizes = packed
    if name is None:
        return pickle.loads(data)
    block = shared_memory.SharedMemory(name=name)
    try:
        copies, at = [], 0
        for size in sizes:
            copy = np.empty(size, dtype=np.uint8)
            copy[:] = np.frombuffer(block.buf, dtype=np.uint8, count=size, offset=at)
            copies.append(copy)
            at += size
    finally:
        block.close()
        block.unlink()
    return pickle.loads(data, buffers=copies)


def _room_for(size: int) -> bool:
    """Whether POSIX shared memory can take ``size`` more bytes, with a 64 MB margin."""
    if os.name != "posix":
        return False
    try:
        return shutil.disk_usage("/dev/shm").free >= 2 * size + 2**26
    except OSError:  # no /dev/shm (e.g. macOS): use the pipe
        return False


def discard_unpacked(futures: Iterable[Future]) -> None:
    """Free the blocks of finished futures of :func:`run_packed` that were never unpacked."""
    for future in futures:
        if not future.done() or future.cancelled() or future.exception() is not None:
            continue
        _, name, _ = future.result()
        if name is None:
            continue
        try:
            block = shared_memory.SharedMemory(name=name)
        except FileNotFoundError:
            continue
        block.close()
        block.unlink()


def run_packed(function: Callable[..., Any], *args: Any) -> Packed:
    """Call ``function(*args)`` (in a worker) and :func:`pack` its result."""
    return pack(function(*args))
