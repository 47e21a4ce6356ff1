"""The memory row of `srarm-twin bench`: a run's peak memory does not grow with its length.

  rss = peak_rss(60.0, Path("runs/m"), rate=100)     # bytes, the kernel's ru_maxrss
  rows = benchmark_memory(quick=True)

Each run is `srarm-twin run` (loop, log, summary, plots) in a fresh wrapper process, so the peak
is the kernel's figure for that command (its log writer included), not this process's.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

_PEAK = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); "
         "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def peak_rss(duration: float, out: Path, *, rate: float = 1000.0, plots: bool = True) -> int:
    """Peak RSS, bytes, of `srarm-twin run --scenario square --preset thesis-square` for duration s
    at rate Hz into out."""
    command = [sys.executable, "-m", "srarm_twin", "run", "--scenario", "square", "--preset", "thesis-square",
               "--duration", f"{duration:g}", "--rate", f"{rate:g}", "--out", str(out), "--force"]
    done = subprocess.run([sys.executable, "-c", _PEAK, *command + ([] if plots else ["--no-plots"])],
                          capture_output=True, text=True, timeout=7200)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {done.stderr.strip()[-400:]}")
    return int(done.stdout.split()[-1]) * 1024  # ru_maxrss: KiB on Linux


def benchmark_memory(*, quick: bool = False) -> list[dict[str, Any]]:
    """Peak RSS of a 600 s run over a 60 s run (target <= 1.5: flat in the run's length) at 1 kHz
    (quick: at 100 Hz, the same 1 s chunks, a tenth of the ticks)."""
    rate = 100.0 if quick else 1000.0
    with tempfile.TemporaryDirectory(prefix="srarm-bench-memory-") as tmp:
        short = peak_rss(60.0, Path(tmp) / "short", rate=rate)
        long = peak_rss(600.0, Path(tmp) / "long", rate=rate)
    what = (f"srarm-twin run, square on thesis-square at {rate:g} Hz, logged, summary and plots; "
            "each in a fresh process (ru_maxrss of the command and its log writer)")
    return [{"key": "memory.growth", "label": "peak memory, a 600 s run over a 60 s run", "unit": "×",
             "value": long / short, "what": what, "target": ("<=", 1.5)},
            {"key": "memory.peak_600s", "label": "peak memory of the 600 s run", "unit": "MiB",
             "value": long / 2**20, "what": what}]
