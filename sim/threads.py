"""A persistent pool of worker threads for batched kernels, the calling thread working too.

numba's own parallel loops (``prange``) hand each call to a pool of OpenMP or TBB workers that
sleep between calls; on a machine whose other core is busy, waking them was measured to take up to
15 ms, far longer than a batch of small scenes takes to step. Here the batch kernels are compiled
``nogil`` and called on chunks of copies from ordinary Python threads: a call splits the copies
into chunks, wakes the workers, and the calling thread takes chunks from the same counter as
they do. A worker that the operating system does not schedule at once costs nothing but its
share of the chunks, which the caller then does itself, so a busy machine runs a call about as
fast as one thread would. Which thread steps which copy changes nothing in the results: each
copy's arithmetic is its own.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS reports it)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class ChunkPool:
    """``workers`` threads that, with the caller, run the chunks of one call at a time.

    ``run(fn, nchunks)`` calls ``fn(c)`` for every ``c`` in ``range(nchunks)`` and returns when
    all have returned; ``fn`` should release the GIL (a ``nogil`` numba kernel) for the threads
    to run at once. An exception raised by a chunk is raised again by ``run``, after the other
    chunks finished. The threads are daemons, started on the first call.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._cv = threading.Condition()
        self._call = 0  # incremented for every run: wakes the workers
        self._fn: Callable[[int], object] | None = None
        self._chunks = 0
        self._taken = 0
        self._finished = 0
        self._error: BaseException | None = None
        self._threads: list[threading.Thread] = []
        self._run_lock = threading.Lock()  # one call at a time

    def run(self, fn: Callable[[int], object], nchunks: int) -> None:
        with self._run_lock:
            if not self._threads:
                self._start()
            with self._cv:
                self._fn, self._chunks, self._taken, self._finished = fn, nchunks, 0, 0
                self._error = None
                self._call += 1
                self._cv.notify_all()
            self._work()
            with self._cv:
                while self._finished < self._chunks:
                    self._cv.wait()
                self._fn = None
                error, self._error = self._error, None
            if error is not None:
                raise error

    def _start(self) -> None:
        for k in range(self.workers):
            thread = threading.Thread(target=self._serve, name=f"sim-batch-{k}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _serve(self) -> None:
        seen = 0
        while True:
            with self._cv:
                while self._call == seen:
                    self._cv.wait()
                seen = self._call
            self._work()

    def _work(self) -> None:
        """Take chunks of the current call until none is left."""
        while True:
            with self._cv:
                fn, c = self._fn, self._taken
                if fn is None or c >= self._chunks:
                    return
                self._taken += 1
            try:
                fn(c)
            except BaseException as exc:  # raised again by run, in the caller
                with self._cv:
                    self._error = self._error or exc
            with self._cv:
                self._finished += 1
                if self._finished == self._chunks:
                    self._cv.notify_all()


_POOLS: dict[int, ChunkPool] = {}


def pool(threads: int) -> ChunkPool:
    """The process's pool for calls on ``threads`` threads (``threads - 1`` workers), shared
    by every batch that uses as many."""
    found = _POOLS.get(threads)
    if found is None:
        found = _POOLS[threads] = ChunkPool(threads - 1)
    return found


__all__ = ["ChunkPool", "available_cores", "pool"]
