"""The body samples a run's monitor keeps for its summary and for `api.Run.follow`, in memory that
does not grow with the run's length.

At most `capacity` samples (tick, positions, phases), in arrays allocated at the first sample.
When the store is full, every other sample after the first is dropped and from then on only
ticks on the doubled spacing are taken: a run of up to `capacity` samples (409.6 s of run time
at the default 0.1-s sampling) keeps every one, and a longer one keeps samples at 2, 4, 8, ...
times the spacing over its whole length, the first one always (its distance starts there) and
the newest one always (its distance ends there).
"""

from __future__ import annotations

import threading

import numpy as np

CAPACITY = 4096


class BodySamples:
    """Body samples by tick, at most `capacity` of them (the module docstring); thread-safe (the
    monitor's thread adds while others read)."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        if capacity < 2:
            raise ValueError(f"BodySamples: capacity {capacity} < 2")
        self.capacity = capacity
        self.stride = 1  # a tick is taken when it is a multiple of `every` * stride
        self.n = 0
        self._ticks: np.ndarray | None = None
        self._x: np.ndarray | None = None
        self._theta: np.ndarray | None = None
        self._newest: tuple[int, np.ndarray, np.ndarray] | None = None  # off the spacing, newer than the rest
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return self.n

    @property
    def nbytes(self) -> int:
        """The bytes the samples' arrays hold (0 before the first sample)."""
        return 0 if self._ticks is None else self._ticks.nbytes + self._x.nbytes + self._theta.nbytes

    def add(self, tick: int, every: int, x, theta) -> None:
        """A sample at `tick` (a multiple of `every`, the monitor's spacing); ignored when it is off the
        current spacing or not newer than the newest (a state heard again)."""
        with self._lock:
            if self.n and tick <= max(self._ticks[self.n - 1], self._newest[0] if self._newest else -1):
                return
            if self.n and tick % (every * self.stride):
                self._newest = (tick, np.array(x, dtype=float), np.array(theta, dtype=float))
                return
            if self._ticks is None:
                self._ticks = np.zeros(self.capacity, dtype=np.int64)
                self._x = np.full((self.capacity, len(x)), np.nan)
                self._theta = np.full((self.capacity, len(theta)), np.nan)
            if self.n == self.capacity:
                self._thin(every)
                if tick % (every * self.stride):
                    self._newest = (tick, np.array(x, dtype=float), np.array(theta, dtype=float))
                    return
            self._ticks[self.n], self._x[self.n], self._theta[self.n] = tick, x, theta
            self.n += 1
            self._newest = None

    def _thin(self, every: int) -> None:
        """Keep the first sample and those on the doubled spacing (the lock is held)."""
        self.stride *= 2
        keep = self._ticks[:self.n] % (every * self.stride) == 0
        keep[0] = True
        k = int(keep.sum())
        self._ticks[:k], self._x[:k], self._theta[:k] = self._ticks[:self.n][keep], self._x[:self.n][keep], \
            self._theta[:self.n][keep]
        self.n = k

    def get(self, tick: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions, phases) of the sample at `tick` (copies), or None."""
        with self._lock:
            if not self.n:
                return None
            if self._newest is not None and self._newest[0] == tick:
                return self._newest[1].copy(), self._newest[2].copy()
            i = int(np.searchsorted(self._ticks[:self.n], tick))
            if i < self.n and self._ticks[i] == tick:
                return self._x[i].copy(), self._theta[i].copy()
            return None

    def arrays(self, upto: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ticks, positions, phases) of the samples up to tick `upto` (all when None), the newest
        included, copies."""
        with self._lock:
            if self._ticks is None:
                return np.zeros(0, dtype=np.int64), np.zeros((0, 0)), np.zeros((0, 0))
            n = self.n if upto is None else int(np.searchsorted(self._ticks[:self.n], upto, side="right"))
            ticks, x, theta = self._ticks[:n].copy(), self._x[:n].copy(), self._theta[:n].copy()
            if self._newest is not None and n == self.n and (upto is None or self._newest[0] <= upto):
                ticks = np.append(ticks, self._newest[0])
                x, theta = np.vstack([x, self._newest[1]]), np.vstack([theta, self._newest[2]])
            return ticks, x, theta
