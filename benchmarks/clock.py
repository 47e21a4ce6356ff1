"""The clock row of `srarm-twin bench`: a RealTimeClock's lateness at 1 kHz."""

from __future__ import annotations

from hardware.realtime import measure_lateness


def benchmark_clock(*, quick: bool = False) -> dict[str, float | int | str]:
    """The `srarm-twin bench` row of the clock: lateness p50/p99/max and overruns at 1 kHz
    over 10 s (1 s when quick), sleeping until 0.2 ms before each deadline, then spinning."""
    seconds = 1.0 if quick else 10.0
    m = measure_lateness(seconds, 1000.0)
    return {"p50_us": m["due_lateness_p50_us"], "p99_us": m["due_lateness_p99_us"],
            "max_us": m["due_lateness_max_us"], "overruns": m["overruns"], "missed": m["missed"],
            "what": f"RealTimeClock at 1 kHz for {seconds:g} s, empty loop, 0.2 ms spin, no real-time tuning; "
                    "lateness after each tick's own deadline, overruns: ticks a period or more late, "
                    "missed: ticks skipped"}
