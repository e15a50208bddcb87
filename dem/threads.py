"""How many numba threads the DEM kernels run on: measured, not guessed (``threads = "auto"``).

Why: on an idle 2-core machine two threads step the default bed about 1.7x as fast as one; on a
machine whose other core is busy with another program, every parallel region waits for a thread
the OS has descheduled, and two threads ran slower than one (1.5x with short OpenMP spinning, 45x
with libgomp's default long spin: dem/__init__.py).  Which count is faster depends on what else
the machine does, and that changes during a run.

:class:`ThreadTuner` picks it by measurement.  It times the stepping calls the caller books with
:meth:`ThreadTuner.record` (work units, e.g. particle sub-steps, and wall seconds) on each
candidate count in turn -- 1 first (the count that never stalls), then doubling up to
``max_threads`` (``candidates``: ``max_threads`` halved down to 1) -- for ``probe_calls`` calls each
(the first call after a switch is not counted: the thread pool wakes up), runs the fastest for a
hold time, and probes again; the hold doubles (up to ``max_hold_s``) while the same count keeps
winning.  A candidate running at less than a third of the best rate so far is dropped after two
counted calls, so a bad count costs little.  The results do not depend on the thread count (the
kernels sum in a fixed chunk order: tests/test_dem_reproducible.py), so switching mid-run changes
nothing but the speed.
"""
from __future__ import annotations

import time

__all__ = ["ThreadTuner"]


class ThreadTuner:
    """Measured choice of the thread count (module doc).  ``threads()`` before a call, ``record``
    after it; ``clock`` is injectable for tests."""

    def __init__(self, max_threads: int, probe_calls: int = 6, first_hold_s: float = 5.0,
                 max_hold_s: float = 80.0, clock=time.perf_counter):
        if int(max_threads) < 1:
            raise ValueError(f"ThreadTuner max_threads = {max_threads!r}: must be >= 1")
        self.max_threads = int(max_threads)
        self.probe_calls = max(1, int(probe_calls))
        self.first_hold_s, self.max_hold_s = float(first_hold_s), float(max_hold_s)
        self._clock = clock
        c, n = [], self.max_threads
        while n > 1:
            c.append(n)
            n //= 2
        self.candidates = c + [1]  # descending; probed in ascending order
        #: the history of choices [(clock time, chosen count)] (a run can report it); ``current``, the
        #: count in use, is set by the probe
        self.choices: list[tuple[float, int]] = []
        self._hold = self.first_hold_s
        self._last_best: int | None = None
        self._start_probe()

    # -------------------------------------------------------------- probing
    def _start_probe(self) -> None:
        self._probing = len(self.candidates) > 1
        self._queue = list(reversed(self.candidates))
        self._rates: dict[int, float] = {}
        self._begin(self._queue.pop(0))

    def _begin(self, n: int) -> None:
        self.current = n
        self._skip = True  # the first call after a switch wakes the pool: not counted
        self._work = 0.0
        self._secs = 0.0
        self._calls = 0

    def _finish_candidate(self) -> None:
        if self._secs > 0:
            self._rates[self.current] = self._work / self._secs
        if self._queue:
            self._begin(self._queue.pop(0))
            return
        best = max(self._rates, key=self._rates.get) if self._rates else self.candidates[-1]
        self._hold = min(2 * self._hold, self.max_hold_s) if best == self._last_best else self.first_hold_s
        self._last_best = best
        self._probing = False
        self.current = best
        now = self._clock()
        self._until = now + self._hold
        self.choices.append((now, best))

    def threads(self) -> int:
        """The thread count for the next call."""
        if not self._probing and len(self.candidates) > 1 and self._clock() >= self._until:
            self._start_probe()
        return self.current

    def record(self, work: float, seconds: float) -> None:
        """Book one call made with :meth:`threads`' count: ``work`` units in ``seconds``."""
        if not self._probing:
            return
        if self._skip:
            self._skip = False
            return
        self._work += float(work)
        self._secs += float(seconds)
        self._calls += 1
        best = max(self._rates.values(), default=0.0)
        slow = self._calls >= 2 and best > 0 and self._secs > 0 and self._work / self._secs < best / 3.0
        if self._calls >= self.probe_calls or slow:
            self._finish_candidate()
