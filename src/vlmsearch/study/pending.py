"""The tasks a study has still to run, built one at a time instead of listed up front.

A study of T trials x C conditions (x G cells for a sweep) has T·C·G tasks. As a list,
each with its own copy of the preset, ``search-study --trials 100000000`` grew memory by
~22 MB/s for minutes before its first trial. `PendingTrials` holds one template task per
cell and the sorted positions the trial log already has, and builds task k on access
(a binary search over the done positions), so the first trial starts at once whatever T
is, and the sequence pickles small (the threaded process executor ships it whole).

Order and indices are those of the list the studies built before: cell-major, then
trial, then condition, skipping what the log holds — results and logs are unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, overload

__all__ = ["PendingTrials"]


class PendingTrials(Sequence[Any]):
    """Tasks ``replace(templates[g], condition=c, trial=i, seed=seed + i)`` not yet done.

    `templates`: one frozen task dataclass per cell (a search study has one); `done`:
    (cell index, condition key, trial) triples already in the log (others are ignored);
    `seeds`: trial i's seed is ``seeds[i]`` instead of ``seed + i`` (then `n_trials` is
    ``len(seeds)``).
    """

    def __init__(
        self,
        templates: Sequence[Any],
        conditions: Sequence[Any],
        n_trials: int,
        seed: int,
        done: Iterable[tuple[int, str, int]] = (),
        seeds: Sequence[int] | None = None,
    ) -> None:
        self._templates = tuple(templates)
        self._conditions = tuple(conditions)
        self._seeds = None if seeds is None else tuple(int(s) for s in seeds)
        self._n_trials = int(n_trials) if self._seeds is None else len(self._seeds)
        self._seed = int(seed)
        col = {c.key: j for j, c in enumerate(self._conditions)}
        per_cell = self._n_trials * len(self._conditions)
        self._total = per_cell * len(self._templates)
        positions = {
            g * per_cell + i * len(self._conditions) + col[key]
            for g, key, i in done
            if 0 <= g < len(self._templates) and key in col and 0 <= i < self._n_trials
        }
        self._done = sorted(positions)

    def __len__(self) -> int:
        return self._total - len(self._done)

    def position(self, k: int) -> int:
        """Position in the full cell x trial x condition grid of pending task `k`."""
        if not 0 <= k < len(self):
            raise IndexError(k)
        # the k-th position not in `done`: after the first `lo` done positions, where
        # `lo` counts the done positions p with p - (their rank) <= k
        lo, hi = 0, len(self._done)
        while lo < hi:
            mid = (lo + hi) // 2
            if self._done[mid] - mid <= k:
                lo = mid + 1
            else:
                hi = mid
        return k + lo

    def cell(self, k: int) -> int:
        """The cell (template index) of pending task `k`."""
        return self.position(k) // max(self._n_trials * len(self._conditions), 1)

    def _task(self, p: int) -> Any:
        n_cond = len(self._conditions)
        g, rest = divmod(p, self._n_trials * n_cond)
        i, j = divmod(rest, n_cond)
        seed = self._seed + i if self._seeds is None else self._seeds[i]
        return dataclasses.replace(
            self._templates[g], condition=self._conditions[j], trial=i, seed=seed
        )

    @overload
    def __getitem__(self, k: int) -> Any: ...

    @overload
    def __getitem__(self, k: slice) -> list[Any]: ...

    def __getitem__(self, k: int | slice) -> Any:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = int(k)
        if k < 0:
            k += len(self)
        return self._task(self.position(k))

    def __iter__(self) -> Iterator[Any]:
        skip = iter(self._done)
        nxt = next(skip, None)
        for p in range(self._total):
            if p == nxt:
                nxt = next(skip, None)
                continue
            yield self._task(p)
