"""A log with one chunk's bytes flipped: info, export, render and compare read every other chunk
and say which was lost (chunk number, time range, message count). Chunks are located with the
official mcap reader's summary, independently of srarm_twin's reader."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from srarm_twin.cli import main
from srarm_twin.logs.reader import LostChunkWarning, load_run, read_parts

DURATION, LOST = 4.0, 2  # s of a 1 kHz run, 1 s chunks; the chunk whose bytes are flipped


@pytest.fixture(scope="module")
def damaged(tmp_path_factory) -> tuple[Path, Path, dict]:
    """(the intact log, a copy with bytes flipped inside chunk LOST's compressed data, that chunk's
    index from the official reader)."""
    folder = tmp_path_factory.mktemp("lost")
    assert main(["run", "--scenario", "square", "--preset", "thesis-square", "--duration", str(DURATION),
                 "--out", str(folder / "run"), "--no-plots"]) == 0
    intact = folder / "run" / "run.mcap"
    with open(intact, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) == 5  # 4 s of ticks, then the stop
    chunk = chunks[LOST]
    data = bytearray(intact.read_bytes())
    middle = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2
    data[middle:middle + 16] = bytes(b ^ 0x5A for b in data[middle:middle + 16])
    broken = folder / "broken.mcap"
    broken.write_bytes(bytes(data))
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    return intact, broken, {"start": chunk.message_start_time, "end": chunk.message_end_time, "counts": counts}


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    status = main(list(args))
    out = capsys.readouterr()
    return status, out.out, out.err


def _named(text: str, lost: dict) -> bool:
    return (f"chunk {LOST} lost (t = {lost['start'] / 1e9:.3f}–{lost['end'] / 1e9:.3f} s, " in text
            and " messages)" in text)


def test_the_reader_keeps_every_other_chunk(damaged):
    intact, broken, lost = damaged
    with pytest.warns(LostChunkWarning, match=f"chunk {LOST} lost"):
        run = load_run(broken)
    whole = load_run(intact)
    t = whole.log_times_ns["/srarm/measurement"]
    keep = (t < lost["start"]) | (t > lost["end"])
    assert 0 < keep.sum() < len(t)
    np.testing.assert_array_equal(run.log_times_ns["/srarm/measurement"], t[keep])
    assert run["/srarm/controller"]["weights"].tobytes() == whole["/srarm/controller"]["weights"][keep].tobytes()
    (gone,) = run.lost
    per_tick = sum(n for n in lost["counts"].values()) - len(whole.time("/srarm/scene"))
    assert gone.number == LOST and gone.messages == (len(t) - keep.sum()) * per_tick // len(t) + 1  # + its scene
    assert run.recovery is not None and _named(run.recovery.note, lost)
    with pytest.warns(LostChunkWarning):
        parts = list(read_parts(broken, ["/srarm/measurement"]))
    assert len(parts) == 4 and sum(len(p.time("/srarm/measurement")) for p in parts) == keep.sum()


def test_info_export_render_and_compare_name_the_lost_chunk(damaged, tmp_path, capsys):
    intact, broken, lost = damaged
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LostChunkWarning)
        t = load_run(intact).log_times_ns["/srarm/measurement"]
    kept = int(((t < lost["start"]) | (t > lost["end"])).sum())

    status, out, err = _cli(capsys, "info", str(broken))
    assert status == 0, err
    assert _named(out, lost) and "LOST: " in out and f"{kept:>8} msgs" in out

    status, out, err = _cli(capsys, "export", str(broken), "--csv", str(tmp_path / "csv"))
    assert status == 0, err
    assert _named(err, lost) and "warning: " in err
    rows = np.loadtxt(tmp_path / "csv" / "srarm_measurement.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(np.rint(rows[:, 0] * 1e3).astype(np.int64), t[(t < lost["start"]) | (t > lost["end"])]
                                  // 1_000_000)

    status, out, err = _cli(capsys, "render", str(broken), "--keyframes", str(tmp_path / "frames"), "--at", "0.5,3.5",
                            "--width", "64", "--height", "48")
    assert status == 0, err
    assert _named(err, lost) and "warning: " in err
    assert len(list((tmp_path / "frames").glob("*.png"))) == 2

    status, out, err = _cli(capsys, "compare", str(broken), "--preset", "thesis-square", "--mode", "replay",
                            "--out", str(tmp_path / "cmp"))
    assert status == 0, err
    assert _named(err, lost) and "warning: " in err
