"""Progress of long CLI jobs on stderr, on a terminal and off one (a log, a pipe, CI).

  with Progress(n_frames, "render hw.mp4", unit="frames") as bar:
      for k in range(n_frames): ...; bar.update(k + 1)
  with tick_progress(n_ticks, "square", period=1e-3) as progress:    # a loop's progress(k, n)
      run_experiment(config, progress=progress)
  say = stage_printer("calibrate"); say("local fit 1/3")              # jobs told in stages
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import TextIO

from hardware.estop import isatty
from tqdm import tqdm


class Progress(AbstractContextManager):
    """One job of `total` units (None: not known yet) on `stream` (default stderr): a tqdm bar on a
    terminal, else a line per `every` % once `quiet` s have passed. update(done, total=None,
    note=""): absolute done units, the total once known, a short note."""

    def __init__(self, total: float | None, label: str, *, unit: str = "", stream: TextIO | None = None,
                 every: float = 5.0, quiet: float = 1.0, number: str = "{:g}") -> None:
        self.stream = sys.stderr if stream is None else stream
        self.label, self.unit, self.every, self.quiet, self.number = label, unit, every, quiet, number
        self.total, self.note = total, ""
        self._started = time.monotonic()
        self._next = every
        self._printed = False
        self._bar = None
        if isatty(self.stream):
            self._bar = tqdm(total=total, desc=label, unit=unit or "it", file=self.stream, leave=False,
                             dynamic_ncols=True)

    def update(self, done: float, total: float | None = None, note: str = "") -> None:
        if total is not None:
            self.total = total
        self.note = note or self.note
        if self._bar is not None:
            if total is not None:
                self._bar.total = total
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(done - self._bar.n)
            return
        if not self.total:
            return
        percent = 100.0 * done / self.total
        if percent + 1e-9 < self._next:
            return
        self._next = (int(percent // self.every) + 1) * self.every
        elapsed = time.monotonic() - self._started
        if elapsed < self.quiet and not self._printed:
            return   # a short job tells nothing
        amount = f"{self.number.format(done)}/{self.number.format(self.total)}" + (f" {self.unit}" if self.unit else "")
        note = f", {self.note}" if self.note else ""
        self.stream.write(f"{self.label}: {percent:3.0f} % ({amount}{note}; {elapsed:.0f} s)\n")
        self.stream.flush()
        self._printed = True

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def tick_progress(total: int, label: str, *, period: float, unit: str = "s sim",
                  **options) -> Iterator[Callable[[int, int], None]]:
    """A loop `progress(k, n)` callback: the run's seconds done (k·period, s) against total·period;
    unit: "s sim" on the twin, "s" on a bench (options as Progress's: stream, every, quiet)."""
    with Progress(round(total * period, 3), label, unit=unit, number="{:.1f}", **options) as bar:
        yield lambda k, _n: bar.update(round(k * period, 3))


def stage_printer(label: str, *, stream: TextIO | None = None, transient: bool = False) -> Callable[[str], None]:
    """A say(message) callback: `label [  12.3 s] message` per stage; transient: on a terminal, one
    line rewritten in place (say("") clears it)."""
    out = sys.stderr if stream is None else stream
    started = time.monotonic()
    rewrite = transient and isatty(out)

    def say(message: str) -> None:
        if rewrite:
            text = f"{label} [{time.monotonic() - started:6.1f} s] {message} …" if message else ""
            out.write("\r\x1b[K" + text)
        elif message:
            out.write(f"{label} [{time.monotonic() - started:6.1f} s] {message}\n")
        out.flush()

    return say
