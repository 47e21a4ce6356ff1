"""The logger and reader round trip, in every writer mode, and what the reader does with bad files."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from srarm_twin.logs.logwriter import LogWriteError
from srarm_twin.logs.reader import LogError, LostChunkWarning, TruncatedLogWarning, load_run
from srarm_twin.logs.runlog import EVENT_TOPIC, RunLogger


def _write(path: Path, writer: str, n: int = 2500, flush_every: int = 1000, *, stop: bool = True,
           period: float = 1e-3) -> dict:
    """Log n ticks of known values (random, so exactness is tested); returns what was logged."""
    rng = np.random.default_rng(7)
    r, y, u = rng.normal(size=(3, n)) * 3
    w = rng.normal(size=(n, 10))
    truth = rng.normal(size=(n, 4))
    with RunLogger(path, period=period, metadata={"ticks": n, "note": "ünïcode"}, attachments={"a.txt": "hello"},
                   flush_every=flush_every, writer=writer) as log:
        for k in range(n):
            log.record(k, float(r[k]), float(y[k]), float(u[k]), {"error": float(r[k] - y[k]), "weights": w[k]},
                       dict(zip(("q", "qdot", "current", "torque"), truth[k].tolist())))
            if k == 10:
                log.event(k, "missed", "deadline", "late by 1 ms")
        if stop:
            log.stopped(n, "completed", "")
    return {"r": r, "y": y, "u": u, "w": w, "truth": truth, "n": n}


@pytest.mark.parametrize("writer", ["inline", "thread", "process"])
def test_round_trip_is_exact_in_every_writer_mode(tmp_path, writer):
    logged = _write(tmp_path / "run.mcap", writer)
    run = load_run(tmp_path / "run.mcap")
    n = logged["n"]
    assert run.recovery is None
    for topic, key in (("/srarm/reference", "r"), ("/srarm/measurement", "y")):
        assert run[topic]["volts"].tobytes() == logged[key].tobytes()
    assert run["/srarm/command"]["volts"][:n].tobytes() == logged["u"].tobytes()
    assert run["/srarm/command"]["volts"][n] == 0.0 and run.time("/srarm/command")[n] == n * 1e-3
    assert run["/srarm/controller"]["weights"].tobytes() == logged["w"].tobytes()
    np.testing.assert_array_equal(run["/srarm/twin"]["torque"], logged["truth"][:, 3])
    np.testing.assert_array_equal(run.log_times_ns["/srarm/measurement"], np.arange(n) * 1_000_000)
    events = run["/srarm/event"]
    assert list(events["kind"]) == ["missed", "stop"] and events["tick"].dtype == np.int64
    assert run.stop_event() == {"tick": n, "kind": "stop", "reason": "completed", "detail": ""}
    assert run.metadata["srarm"] == {"ticks": str(n), "note": "ünïcode"}
    assert run.metadata["srarm.log"]["ticks_per_chunk"] == "1000" and run.attachments["a.txt"] == b"hello"
    assert len(run.time("/srarm/scene")) == 3  # one per chunk
    assert run.period == 1e-3 and run.duration == pytest.approx(2.5)


def test_batch_values_nonfinite_and_text_state(tmp_path):
    with RunLogger(tmp_path / "b.mcap", period=0.01, writer="inline") as log:
        for k in range(5):
            v = np.array([1.0, -2.0, np.nan if k == 2 else 3.0])
            log.record(k, v, v * 2, v * 3, {"mode": "hold", "gain": np.array([[1, 2], [3, 4]])}, None)
        log.stopped(5, "safety", "tripped")
    run = load_run(tmp_path / "b.mcap")
    y = run["/srarm/measurement"]["volts"]
    assert y.shape == (5, 3) and np.isnan(y[2, 2]) and y[4, 2] == 6.0
    assert run["/srarm/controller"]["gain"].shape == (5, 2, 2)
    assert "/srarm/transform" not in run and "/srarm/twin" not in run  # no transforms for batch runs
    assert run.stop_event()["reason"] == "safety"


def test_record_errors_are_clear(tmp_path):
    log = RunLogger(tmp_path / "e.mcap", period=1e-3, writer="inline")
    log.record(0, 1.0, 1.0, 1.0, {"error": 0.0}, None)
    with pytest.raises(LogWriteError, match="tick 1: cannot log this tick like the first one"):
        log.record(1, 1.0, 1.0, 1.0, {"wrong": 0.0}, None)
    log.close()
    log.close()  # harmless twice
    with pytest.raises(LogWriteError, match="after close"):
        log.record(2, 1.0, 1.0, 1.0, {"error": 0.0}, None)
    with pytest.raises(ValueError, match="period must be a positive"):
        RunLogger(tmp_path / "x.mcap", period=0.0)
    with pytest.raises(ValueError, match="log writer mode must be one of"):
        RunLogger(tmp_path / "y.mcap", period=1e-3, writer="fast")


@pytest.fixture(scope="module")
def complete(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cut") / "run.mcap"
    _write(path, "inline", n=3500, flush_every=1000)
    return path


def _chunks(data: bytes) -> list[tuple[int, int, int]]:
    """(start, end, end of its message indexes) of each chunk record, walking the file by hand."""
    import struct
    pos, out = 8, []
    while pos < len(data):
        op, n = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, pos + 9 + n, pos + 9 + n))
        elif op == 0x07 and out:
            out[-1] = (out[-1][0], out[-1][1], pos + 9 + n)
        elif op == 0x0F:
            break
        pos += 9 + n
    return out


def _chunk_ends(data: bytes) -> list[int]:
    return [group_end for _, _, group_end in _chunks(data)]


def test_every_truncation_recovers_the_complete_chunks(complete, tmp_path):
    data = complete.read_bytes()
    chunks = _chunks(data)
    assert len(chunks) == 4  # 3500 ticks in chunks of 1000 (the last one also holds the stop)
    for i in range(3):
        group_end = chunks[i][2]
        next_start, next_end = chunks[i + 1][0], chunks[i + 1][1]
        for cut in (group_end, group_end + 1, (next_start + next_end) // 2, next_end - 1):
            part = tmp_path / f"cut{cut}.mcap"
            part.write_bytes(data[:cut])
            with pytest.warns(TruncatedLogWarning, match="truncated log"):
                run = load_run(part)
            ticks = run.log_times_ns["/srarm/measurement"] // 1_000_000
            assert np.array_equal(ticks, np.arange(1000 * (i + 1))), (cut, len(ticks))
            rec = run.recovery
            assert rec.truncated and rec.chunks == i + 1 and not rec.stopped
            assert rec.last_time == pytest.approx((1000 * (i + 1) - 1) * 1e-3)
            assert rec.planned_duration == pytest.approx(3.5) and rec.chunk_duration == 1.0
            assert (rec.discarded_bytes > 0) == (cut != group_end)
            assert f"data up to t = {rec.last_time:.3f} s of a planned 3.500 s" in rec.note


def test_a_file_killed_before_any_chunk_has_metadata_but_no_messages(complete, tmp_path):
    data = complete.read_bytes()
    part = tmp_path / "early.mcap"
    part.write_bytes(data[:_chunks(data)[0][1] - 50])  # inside the first chunk
    with pytest.warns(TruncatedLogWarning):
        run = load_run(part)
    assert run.recovery.chunks == 0 and len(run.time("/srarm/measurement")) == 0
    assert run["/srarm/measurement"]["volts"].shape == (0,)  # empty, with the schema's fields
    assert run.metadata["srarm"]["ticks"] == "3500" and run.attachments["a.txt"] == b"hello"


def test_a_zero_filled_tail_counts_as_truncation(complete, tmp_path):
    data = complete.read_bytes()
    part = tmp_path / "zeros.mcap"
    part.write_bytes(data[:_chunk_ends(data)[1]] + bytes(5000))
    with pytest.warns(TruncatedLogWarning):
        run = load_run(part)
    assert run.recovery.chunks == 2 and run.recovery.discarded_bytes == 5000


@pytest.mark.parametrize("content, match", [
    (b"", "empty"),
    (b"hello world, not a log at all", "not an MCAP file"),
    (b"\x89MCAP", "truncated before its first record"),
])
def test_not_mcap_files_raise_one_clear_error(tmp_path, content, match):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError, match=match):
        load_run(path)


def test_corruption_inside_a_chunk_costs_that_chunk_only(complete, tmp_path):
    data = bytearray(complete.read_bytes())
    ends = _chunk_ends(bytes(data))
    data[ends[0] + 200] ^= 0xFF  # inside the second chunk's compressed bytes
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(data))
    with pytest.warns(LostChunkWarning, match=r"chunk 1 lost \(t = 1.000–1.999 s, 7001 messages\): .*CRC|crc"):
        run = load_run(path)
    ticks = run.log_times_ns["/srarm/measurement"] // 1_000_000
    assert np.array_equal(ticks, np.r_[0:1000, 2000:3500]) and run.stop_event()["tick"] == 3500
    garbage = bytearray(complete.read_bytes())
    garbage[ends[0]] = 0x42  # an opcode that does not exist where the second chunk should start
    path.write_bytes(bytes(garbage))
    with pytest.warns(LostChunkWarning, match="chunk 1 lost .*no chunk record at byte"):
        run = load_run(path)
    assert len(run.time("/srarm/measurement")) == 2500 and [c.number for c in run.lost] == [1]
    path.write_bytes(bytes(garbage[:ends[2]]))  # no summary: the walk skips the record it cannot name
    with pytest.warns(TruncatedLogWarning, match="recovered 2 complete chunks"):
        run = load_run(path)
    ticks = run.log_times_ns["/srarm/measurement"] // 1_000_000
    assert np.array_equal(ticks, np.r_[0:1000, 2000:3000])
    whole = load_run(complete)["/srarm/measurement"]["volts"]
    assert run["/srarm/measurement"]["volts"].tobytes() == np.r_[whole[:1000], whole[2000:3000]].tobytes()


def test_a_damaged_message_index_falls_back_to_the_librarys_split_and_a_damaged_header_loses_its_chunk(
        complete, tmp_path):
    data = complete.read_bytes()
    chunks = _chunks(data)
    whole = load_run(complete)
    path = tmp_path / "index.mcap"
    _, end, _ = chunks[1]
    path.write_bytes(data[:end + 20] + bytes(40) + data[end + 60:])  # the first index record's entries
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the data are intact: nothing lost, nothing to warn of
        run = load_run(path)
    assert run["/srarm/controller"]["weights"].tobytes() == whole["/srarm/controller"]["weights"].tobytes()
    start = chunks[2][0]
    path.write_bytes(data[:start + 25] + b"\xff" * 8 + data[start + 33:])  # chunk 2's uncompressed size
    with pytest.warns(LostChunkWarning, match="chunk 2 lost"):
        run = load_run(path)
    assert len(run.time("/srarm/measurement")) == 2500


def test_missing_file_and_unknown_names(complete, tmp_path):
    with pytest.raises(LogError, match="does not exist"):
        load_run(tmp_path / "nope.mcap")
    run = load_run(complete)
    with pytest.raises(LogError, match=r"no topic '/srarm/measurment'; did you mean '/srarm/measurement'\?"):
        run["/srarm/measurment"]
    with pytest.raises(LogError, match=r"no field of '/srarm/controller' 'weight'; did you mean 'weights'\?"):
        run.field("/srarm/controller", "weight")
    with pytest.raises(LogError, match="no topic '/srarm/x'"):
        load_run(complete, topics=["/srarm/x"])
    only = load_run(complete, topics=["/srarm/command"])
    assert list(only.topics) == ["/srarm/command"]


def test_complete_file_without_a_stop_is_flagged(tmp_path):
    _write(tmp_path / "nostop.mcap", "inline", n=300, stop=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not truncated: no warning
        run = load_run(tmp_path / "nostop.mcap")
    assert run.recovery is not None and not run.recovery.truncated and "no stop event" in run.recovery.note


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    from srarm_twin.cli import main
    status = main(list(args))
    out = capsys.readouterr()
    return status, out.out, out.err


def test_cli_info_export_and_their_errors(complete, tmp_path, capsys):
    status, out, err = _cli(capsys, "info", str(complete))
    assert status == 0, err
    assert "/srarm/measurement" in out and "3500 msgs" in out and "attachment a.txt" in out
    csv_dir = tmp_path / "csv"
    status, out, err = _cli(capsys, "export", str(complete), "--csv", str(csv_dir), "--topic", "/srarm/controller",
                            "--topic", "/srarm/event")
    assert status == 0, err
    lines = (csv_dir / "srarm_controller.csv").read_text().splitlines()
    assert lines[0].split(",")[:4] == ["time", "error", "weights[0]", "weights[1]"] and len(lines) == 3501
    first = [float(v) for v in lines[1].split(",")]
    run = load_run(complete)
    assert first[0] == 0.0 and first[2:] == run["/srarm/controller"]["weights"][0].tolist()
    assert (csv_dir / "srarm_event.csv").read_text().splitlines()[1].startswith("0.01,10,missed,deadline")
    # truncated: info reports the recovery
    data = complete.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    status, out, _ = _cli(capsys, "info", str(cut))
    assert status == 0 and "RECOVERY: " in out and "truncated log" in out
    # errors: one line each, exit status 2
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a log")
    for args, match in ((("info", str(bad)), "not an MCAP file"),
                        (("export", str(cut), "--csv", str(tmp_path / "csv2"), "--topic", "/srarm/comand"), "did you mean"),
                        (("info", str(tmp_path / "missing.mcap")), "does not exist")):
        status, _, err = _cli(capsys, *args)
        assert status == 2 and len(err.strip().splitlines()) == 1 and match in err, err


def test_the_console_entry_point_reports_a_bad_log_in_one_line(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes([0x42]) + bytes(20) + b"junk")
    done = subprocess.run([sys.executable, "-m", "srarm_twin", "info", str(bad)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1
    assert done.stderr.startswith("srarm-twin info: error: ") and "corrupt" in done.stderr


def test_describe_mentions_the_metadata(tmp_path):
    from srarm_twin.logs.reader import describe
    path = tmp_path / "m.mcap"
    meta = {"scenario": json.dumps({"name": "square"}), "controller": "afir", "rate": "1000.0", "ticks": "2",
            "host": "bench-pc", "command_line": "srarm-twin run --scenario square"}
    with RunLogger(path, period=1e-3, metadata=meta, writer="inline") as log:
        for k in range(2):
            log.record(k, 0.0, 0.0, 0.0, {"error": 0.0}, None)
        log.stopped(2, "completed", "")
    text = "\n".join(describe(load_run(path)))
    assert "scenario square" in text and "controller afir" in text and "host bench-pc" in text
    assert "command line: srarm-twin run --scenario square" in text and "stopped at tick 2: completed" in text


def test_describe_says_how_the_log_was_written_and_whether_the_loop_waited(tmp_path, monkeypatch):
    """A thread writer slowed to 50 ms a chunk while the loop hands it chunks at once: the loop
    waits, and info reports the waits the logger counted."""
    import time

    from srarm_twin.logs import logsink
    from srarm_twin.logs.reader import describe
    real = logsink._dispatch

    def slow(writer, op, args):
        if op == "chunk":
            time.sleep(0.05)
        return real(writer, op, args)

    monkeypatch.setattr(logsink, "_dispatch", slow)
    path = tmp_path / "w.mcap"
    with RunLogger(path, period=1e-3, writer="thread", flush_every=10) as log:
        for k in range(50):
            log.record(k, 0.0, 0.0, 0.0, {"error": 0.0}, None)
        log.stopped(50, "completed", "")
        waits = log._waits
    assert waits >= 2, "five chunks handed over at once to a writer that takes 50 ms each"
    line = next(x for x in describe(load_run(path)) if x.startswith("  log: "))
    assert line.startswith("  log: writer thread, 5 chunks of 10 ticks, the loop waited for the writer at "
                           f"{waits} chunk boundaries (") and line.endswith(" ms in all)"), line
    assert not any(x.startswith("  other metadata") for x in describe(load_run(path))), "not listed twice"


def test_export_a_chunk_at_a_time_holds_every_message_of_the_whole_loaded_run(complete, tmp_path):
    import csv

    from srarm_twin.logs.csvexport import export_csv, topic_filename
    run = load_run(complete)  # every topic decoded at once
    paths = export_csv(complete, tmp_path / "csv")  # 4 chunks, read one at a time
    assert [p.name for p in paths] == [topic_filename(t) for t in sorted(run.topics)] and len(paths) == 9
    for topic in run.topics:
        with open(tmp_path / "csv" / topic_filename(topic), newline="") as f:
            header, *rows = csv.reader(f)
        assert header[0] == "time" and [float(r[0]) for r in rows] == run.time(topic).tolist(), topic
        for name, values in run[topic].items():
            if values.dtype != object:  # numbers round-trip; a list's items are NAME[i]
                names = [name] if values.ndim == 1 else [f"{name}[{i}]" for i in range(values.shape[1])]
                got = [[float(r[header.index(c)]) for c in names] for r in rows]
                assert got == values.reshape(len(values), -1).tolist(), (topic, name)
            else:  # text as it is, anything else as JSON
                want = [v if isinstance(v, str) else json.loads(json.dumps(v)) for v in values.tolist()]
                got = [r[header.index(name)] for r in rows]
                assert [g if isinstance(w, str) else json.loads(g) for g, w in zip(got, want)] == want, (topic, name)


def test_named_topics_decompress_each_chunk_once_and_read_as_all_topics_do(complete, tmp_path, monkeypatch):
    from srarm_twin.logs.logindex import LogIndex

    whole = load_run(complete)   # every topic, each cut when asked for
    topics = ["/srarm/measurement", "/srarm/controller", EVENT_TOPIC]
    calls = []
    real = LogIndex.chunk_records
    monkeypatch.setattr(LogIndex, "chunk_records", lambda self, chunk, **kw: (calls.append(chunk.number),
                                                                             real(self, chunk, **kw))[1])
    named = load_run(complete, topics=topics)
    def exact(columns):  # bytes of numbers, the objects themselves of text fields
        return {k: v.tolist() if v.dtype == object else (v.dtype, v.tobytes()) for k, v in columns.items()}

    values = {t: exact(named[t]) for t in topics}
    assert sorted(calls) == list(range(len(_chunks(complete.read_bytes()))))   # each chunk once
    for t in topics:
        assert values[t] == exact(whole[t]) and named.times[t].tobytes() == whole.times[t].tobytes()
    data = bytearray(complete.read_bytes())
    data[_chunk_ends(bytes(data))[0] + 200] ^= 0xFF  # the second chunk lost: the same ticks either way
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(data))
    with pytest.warns(LostChunkWarning):
        lost_all, lost_named = load_run(path), load_run(path, topics=topics[:1])
    assert lost_named[topics[0]]["volts"].tobytes() == lost_all[topics[0]]["volts"].tobytes()
    assert [c.number for c in lost_named.lost] == [1]


def test_a_cut_inside_a_chunks_message_indexes_keeps_all_of_that_chunk(complete, tmp_path):
    """A kill while the indexes after a chunk are written: the chunk itself is complete, so all
    its messages read back (found without the indexes), not only those of the indexed topics."""
    import struct
    data = complete.read_bytes()
    start, end, group_end = _chunks(data)[1]
    first_index_end = end + 9 + struct.unpack_from("<Q", data, end + 1)[0]
    assert end < first_index_end < group_end  # the chunk has several message indexes
    whole = load_run(complete)
    upto = whole.log_times_ns["/srarm/measurement"][1999]
    for cut in (first_index_end, first_index_end + 5, group_end - 1):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        with pytest.warns(TruncatedLogWarning):
            run = load_run(part)
        assert run.recovery.chunks == 2
        for topic in whole.topics:
            expected = np.count_nonzero(whole.log_times_ns[topic] <= upto)
            assert len(run.time(topic)) == expected, (cut, topic)
            assert len(run[topic][next(iter(run[topic]))]) == expected
