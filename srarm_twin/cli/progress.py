"""A terminal progress bar for long work (tqdm), silent when stderr is not a terminal."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm


@contextmanager
def tick_progress(total: int, label: str, *, period: float) -> Iterator[Callable[[int, int], None]]:
    """A loop `progress(k, n)` callback drawing simulated seconds done against the total."""
    bar = tqdm(total=round(total * period, 3), desc=label, unit="s", unit_scale=False,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]",
               disable=not sys.stderr.isatty(), leave=False)

    def update(k: int, _n: int) -> None:
        bar.update(round(k * period - bar.n, 3))

    try:
        yield update
    finally:
        bar.close()
