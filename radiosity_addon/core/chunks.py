"""Running a stage's work in chunks on worker threads, and driving a stage to its end.

A stage is a generator: it yields between slices of work (so a modal operator can redraw)
and returns its frozen result. ``finish`` runs one to completion, as a test or a batch
caller does.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from typing import TypeVar

import numpy as np

T = TypeVar("T")
Stage = Generator[None, None, T]


def finish(stage: Stage[T]) -> T:
    """Run a stage generator to its end and return its result."""
    while True:
        try:
            next(stage)
        except StopIteration as stop:
            return stop.value


class Chunks:
    """Runs ``work(slice, rng)`` over ``n`` items, ``workers`` chunks in flight at once.

    Numpy on one chunk overlaps Embree on the other (both release the GIL), which keeps
    both cores busy; a new chunk starts the moment one ends. Each chunk gets its own
    generator, seeded in order from the bake's: the same seed gives the same bake however
    the threads interleave."""

    def __init__(self, rng: np.random.Generator, workers: int, threads: int) -> None:
        self.rng = rng
        self.workers = workers  # split the work into a multiple of this many chunks
        self.threads = threads  # threads that run them: 1 on one core

    def run(
        self,
        n: int,
        chunk: int,
        work: Callable[[slice, np.random.Generator], None],
        done: Callable[[float], None] | None = None,
    ) -> Iterator[None]:
        """Yields as each chunk finishes; ``done(fraction)`` reports how far it is."""
        # equal chunks of at most ``chunk``, a multiple of ``workers`` of them, so that the
        # last one does not run alone
        k = -(-n // chunk)
        k += -k % self.workers
        edges = sorted({n * i // k for i in range(k + 1)}) if n else []
        count = len(edges) - 1 if edges else 0
        seeds = self.rng.integers(0, 2**63, size=count)

        def run(i: int) -> None:
            work(slice(edges[i], edges[i + 1]), np.random.default_rng(seeds[i]))

        with ThreadPoolExecutor(self.threads) as pool:
            flying = {pool.submit(run, i) for i in range(min(self.threads, count))}
            queued = len(flying)
            finished = 0
            while flying:
                ended, flying = wait(flying, return_when=FIRST_COMPLETED)
                for f in ended:
                    f.result()  # a worker's exception surfaces here
                finished += len(ended)
                while queued < count and len(flying) < self.threads:
                    flying.add(pool.submit(run, queued))
                    queued += 1
                if done is not None:
                    done(min(1.0, finished / max(count, 1)))
                yield
