"""Progress off a terminal: a line each time a job passes another 5 %, none for a job shorter
than `quiet`; the loop's tick callback counted in simulated seconds; stages one line each."""

from __future__ import annotations

import io
import re

from srarm_twin.cli.progress import Progress, stage_printer, tick_progress


def lines(stream: io.StringIO) -> list[str]:
    return stream.getvalue().splitlines()


def test_a_line_per_five_percent_off_a_terminal() -> None:
    out = io.StringIO()
    bar = Progress(None, "validate", unit="tasks", stream=out, quiet=0.0)
    for done in range(0, 201):          # 200 tasks, total known only from the first update on
        bar.update(done, 200, note=f"task {done}")
    bar.close()
    got = [int(re.match(r"validate:\s+(\d+) % \(\d+/200 tasks, task \d+; \d+ s\)$", line).group(1))
           for line in lines(out)]
    assert got == list(range(5, 101, 5))


def test_a_job_shorter_than_quiet_tells_nothing_and_coarse_updates_skip_no_line() -> None:
    out = io.StringIO()
    bar = Progress(10, "render", stream=out, quiet=3600.0)
    for done in range(11):
        bar.update(done)
    assert out.getvalue() == ""
    out = io.StringIO()
    bar = Progress(3, "render", stream=out, quiet=0.0)
    for done in (1, 2, 3):              # 33 %, 67 %, 100 %: one line each
        bar.update(done)
    assert [line.split()[1] for line in lines(out)] == ["33", "67", "100"]


def test_tick_progress_counts_simulated_seconds() -> None:
    out = io.StringIO()
    with tick_progress(20_000, "square", period=1e-3, stream=out, quiet=0.0) as progress:
        for k in range(0, 20_001, 1000):   # the loop calls it every 1000 ticks = 5 %
            progress(k, 20_000)
    got = [re.match(r"square:\s+(\d+) % \((\d+\.\d)/20\.0 s sim; \d+ s\)$", line).groups() for line in lines(out)]
    assert got == [(str(5 * i), f"{i:.1f}") for i in range(1, 21)]


def test_stage_printer_one_line_per_stage_off_a_terminal() -> None:
    out = io.StringIO()
    say = stage_printer("calibrate", stream=out, transient=True)   # transient only on a terminal
    say("global stage")
    say("local fit 1/3")
    say("")
    assert [re.sub(r"\[\s*[\d.]+ s\]", "[t]", line) for line in lines(out)] == [
        "calibrate [t] global stage", "calibrate [t] local fit 1/3"]
