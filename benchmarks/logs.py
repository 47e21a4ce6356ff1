"""How much logging slows a twin run, and whether our chunk encoder still earns its place.

  result = logging_overhead(duration=20.0)        # {"bare_s", "logged_s", "ratio", ...}
  python -m benchmarks.logs --duration 20     # prints the table
  writers = writer_comparison(ticks=10_000)       # the mcap library's Writer vs ours, same messages
  python -m benchmarks.logs --writers         # prints that
  python -m benchmarks.logs --zstd            # the chunks' zstd parameters against zstd's levels

Each repeat runs the same scenario on the same preset three ways in this process: no
recorder (bare), a recorder that does nothing (the loop's own cost of handing the tick to
a recorder: controller.state and the twin's ground truth), and the RunLogger in each writer
mode asked for. Times are the minimum over repeats of the loop's wall time plus closing the
log (so the writer's last chunk and summary count); ratio = logged / bare.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any


class _NullRecorder:
    def record(self, *args: Any) -> None:
        pass

    def stopped(self, *args: Any) -> None:
        pass


def _one(scenario: str, duration: float, recorder_factory) -> tuple[float, float]:
    from srarm_twin.experiments.experiment import RunConfig, prepare
    from srarm_twin.experiments.loop import run_loop
    from srarm_twin.plant.daq import open_twin_daq

    prep = prepare(RunConfig(scenario=scenario, duration=duration, plots=False, command_line="logbench"))
    with open_twin_daq(prep.params, prep.period) as daq:
        clock = daq.native_clock(prep.period)
        start, cpu = time.perf_counter(), time.thread_time()
        recorder = recorder_factory(prep)
        try:
            run_loop(prep.controller, daq, clock, prep.references, recorder=recorder)
        finally:
            if hasattr(recorder, "close"):
                recorder.close()
        return time.perf_counter() - start, time.thread_time() - cpu


def logging_overhead(*, scenario: str = "square", duration: float = 10.0, repeats: int = 3,
                     modes: Sequence[str] = ("process", "thread", "inline")) -> dict[str, Any]:
    """Times (s) of the same twin run bare, with a null recorder and logged per writer mode.

    Returns {"bare_s", "null_s", "null_ratio", "logged_s": {mode: s}, "ratio": {mode: logged/bare},
    "cpu": {case: s}, "cpu_ratio": {case: cpu/bare cpu}, "ticks", "scenario", "duration"}: wall
    times, and the CPU time of the loop's own thread (what a hardware loop feels: in "process"
    mode the encoding runs on another core; on a loaded machine wall ratios mislead).
    """
    from srarm_twin.logs.runlog import RunLogger

    best: dict[str, float] = {}
    cpu: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="srarm-logbench-") as tmp:
        def logger(mode: str):
            return lambda prep: RunLogger(Path(tmp) / f"{mode}.mcap", period=prep.period, params=prep.params,
                                          writer=mode)

        for _ in range(repeats):
            cases = {"bare": lambda prep: None, "null": lambda prep: _NullRecorder()}
            cases.update({m: logger(m) for m in modes})
            for name, factory in cases.items():
                elapsed, used = _one(scenario, duration, factory)
                best[name] = min(best.get(name, float("inf")), elapsed)
                cpu[name] = min(cpu.get(name, float("inf")), used)
    bare = best.pop("bare")
    null = best.pop("null")
    return {"scenario": scenario, "duration": duration, "ticks": round(duration * 1000), "bare_s": bare,
            "null_s": null, "null_ratio": null / bare, "logged_s": best,
            "ratio": {m: t / bare for m, t in best.items()},
            "cpu": cpu, "cpu_ratio": {m: t / cpu["bare"] for m, t in cpu.items()}}


def _tick_values(ticks: int) -> dict[str, Any]:
    """Random values of a twin AFIR run's ticks (what RunLogger.record receives)."""
    import numpy as np

    rng = np.random.default_rng(0)
    return {"ryu": rng.normal(size=(ticks, 3)), "w": rng.normal(size=(ticks, 10)), "truth": rng.normal(size=(ticks, 4))}


def _ours(path: Path, values: dict[str, Any]) -> None:
    """RunLogger, the encoding on this thread ("inline"): batch-encoded chunks of ~1 s."""
    from srarm_twin.logs.runlog import RunLogger

    ryu, w, truth = values["ryu"], values["w"], values["truth"]
    with RunLogger(path, period=1e-3, writer="inline") as log:
        for k in range(len(ryu)):
            r, y, u = ryu[k].tolist()
            log.record(k, r, y, u, {"error": r - y, "weights": w[k]},
                       dict(zip(("q", "qdot", "current", "torque"), truth[k].tolist())))
        log.stopped(len(ryu), "completed", "")


def _library(path: Path, values: dict[str, Any]) -> None:
    """The same topics and payload fields through mcap.writer.Writer, one add_message per message
    (payloads by orjson, the fastest per-message JSON at hand), zstd chunks of ~1 s of ticks."""
    import math

    import orjson
    from mcap.writer import CompressionType, Writer

    from srarm_twin.logs import foxglove
    from srarm_twin.logs.runlog import EVENT_SCHEMA, TWIN_SCHEMA, VOLTS_SCHEMA, _state_schema

    ryu, w, truth = values["ryu"], values["w"], values["truth"]
    geometry = foxglove.ArmGeometry()
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=1 << 30)
        writer.start(profile="", library="logbench")

        def channel(topic: str, schema: dict[str, Any]) -> int:
            sid = writer.register_schema(schema.get("title", topic), "jsonschema", orjson.dumps(schema))
            return writer.register_channel(topic, "json", sid)

        volts = {name: channel(f"/srarm/{name}", VOLTS_SCHEMA) for name in ("reference", "measurement", "command")}
        ctl = channel("/srarm/controller", _state_schema([("error", ()), ("weights", (10,))]))
        twin = channel("/srarm/twin", TWIN_SCHEMA)
        tf_schema = foxglove.frame_transform_schema()
        tf, tf_true = channel("/srarm/transform", tf_schema), channel("/srarm/transform_true", tf_schema)
        scene = channel("/srarm/scene", foxglove.scene_update_schema())
        event = channel("/srarm/event", EVENT_SCHEMA)
        dumps, add = orjson.dumps, writer.add_message
        for k in range(len(ryu)):
            t = k * 1_000_000
            if k % 1000 == 0:
                if k:
                    writer.flush()  # one chunk per second of ticks, as ours
                add(scene, t, dumps(foxglove.arm_scene(t, geometry, truth=True)), t, 0)
            r, y, u = ryu[k].tolist()
            q, qdot, current, torque = truth[k].tolist()
            add(volts["reference"], t, dumps({"volts": r}), t, k)
            add(volts["measurement"], t, dumps({"volts": y}), t, k)
            add(volts["command"], t, dumps({"volts": u}), t, k)
            add(ctl, t, dumps({"error": r - y, "weights": w[k].tolist()}), t, k)
            add(twin, t, dumps({"q": q, "qdot": qdot, "current": current, "torque": torque}), t, k)
            angle = (y - geometry.offset) / geometry.volts_per_rad
            for channel_id, parent_child, a in ((tf, "link", angle), (tf_true, "link_true", q)):
                msg = foxglove.frame_transform(t, "world", parent_child, geometry.hinge,
                                               (0.0, math.sin(a / 2), 0.0, math.cos(a / 2)))
                add(channel_id, t, dumps(msg), t, k)
        t = len(ryu) * 1_000_000
        add(volts["command"], t, b'{"volts":0.0}', t, 0)
        add(event, t, dumps({"tick": len(ryu), "kind": "stop", "reason": "completed", "detail": ""}), t, 0)
        writer.finish()


def writer_comparison(*, ticks: int = 10_000, repeats: int = 5) -> dict[str, Any]:
    """Seconds (median of repeats, interleaved) to write the same ticks' messages to an MCAP file
    with our RunLogger (inline) and with the mcap library's Writer; per tick in µs; and the two
    files' message counts per topic (they must agree: the same work)."""
    import statistics

    from srarm_twin.logs.reader import count_messages

    values = _tick_values(ticks)
    times: dict[str, list[float]] = {"ours": [], "library": []}
    with tempfile.TemporaryDirectory(prefix="srarm-logbench-") as tmp:
        for _ in range(repeats):
            for name, write in (("ours", _ours), ("library", _library)):
                start = time.perf_counter()
                write(Path(tmp) / f"{name}.mcap", values)
                times[name].append(time.perf_counter() - start)
        topics = ["/srarm/reference", "/srarm/measurement", "/srarm/command", "/srarm/controller", "/srarm/twin",
                  "/srarm/transform", "/srarm/transform_true", "/srarm/scene", "/srarm/event"]
        counts = {name: count_messages(Path(tmp) / f"{name}.mcap", topics) for name in times}
        sizes = {name: (Path(tmp) / f"{name}.mcap").stat().st_size for name in times}
    med = {name: statistics.median(v) for name, v in times.items()}
    return {"ticks": ticks, "repeats": repeats, "median_s": med, "all_s": times,
            "per_tick_us": {name: 1e6 * v / ticks for name, v in med.items()},
            "library_over_ours": med["library"] / med["ours"], "counts": counts, "bytes": sizes}


def benchmark_writers(*, quick: bool = False) -> dict[str, Any]:
    """The `srarm-twin bench` row of the log writer: seconds of the mcap library's Writer over ours
    for the same ticks' messages, per interleaved repeat (10 000 ticks, 5 repeats; quick: 2 000
    and 3). Above 1, our chunk encoder earns its place."""
    ticks, repeats = (2_000, 3) if quick else (10_000, 5)
    r = writer_comparison(ticks=ticks, repeats=repeats)
    if r["counts"]["ours"] != r["counts"]["library"]:
        raise RuntimeError(f"the two files differ, so the work was not the same: {r['counts']}")
    return {"values": [lib / ours for lib, ours in zip(r["all_s"]["library"], r["all_s"]["ours"])], "unit": "×",
            "what": (f"{ticks} ticks of an AFIR run's messages, {repeats} interleaved repeats, the same messages in "
                     f"both files; ours {r['per_tick_us']['ours']:.1f} µs/tick, the library's "
                     f"{r['per_tick_us']['library']:.1f} (benchmarks.logs.writer_comparison)"),
            "target": (">=", 1.0)}


def compression_comparison(*, duration: float = 10.0, repeats: int = 5) -> dict[str, Any]:
    """The chunks of a logged twin run (square, AFIR, `duration` s) compressed with the log's own
    zstd parameters (logwriter._compressor) and with zstd levels -1, 1 and 3: {"chunks", "bytes_in",
    "median_s": {name: s for all chunks, median of interleaved repeats}, "bytes_out": {name: bytes}}."""
    import statistics

    import zstandard

    from srarm_twin.logs.logindex import LogIndex
    from srarm_twin.logs.logwriter import _compressor
    from srarm_twin.logs.runlog import RunLogger

    with tempfile.TemporaryDirectory(prefix="srarm-logbench-") as tmp:
        path = Path(tmp) / "run.mcap"
        _one("square", duration, lambda prep: RunLogger(path, period=prep.period, params=prep.params, writer="inline"))
        with LogIndex.open(path) as log:
            chunks = [log.chunk_records(chunk) for chunk in log.chunks]
    compressors = {"ours": _compressor(), **{f"level {k}": zstandard.ZstdCompressor(level=k).compress
                                              for k in (-1, 1, 3)}}
    times: dict[str, list[float]] = {name: [] for name in compressors}
    for _ in range(repeats):
        for name, compress in compressors.items():
            start = time.perf_counter()
            for chunk in chunks:
                compress(chunk)
            times[name].append(time.perf_counter() - start)
    return {"chunks": len(chunks), "bytes_in": sum(map(len, chunks)),
            "median_s": {name: statistics.median(v) for name, v in times.items()},
            "bytes_out": {name: sum(len(compress(c)) for c in chunks) for name, compress in compressors.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.logs", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="square", help="scenario to run (default: square)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default: 10)")
    p.add_argument("--repeats", type=int, default=3, help="repeats; the minimum counts (default: 3)")
    p.add_argument("--modes", default="process,thread,inline", help="writer modes, comma separated")
    p.add_argument("--writers", action="store_true",
                   help="instead: the mcap library's Writer against ours on the same 10 s of ticks")
    p.add_argument("--zstd", action="store_true",
                   help="instead: a --duration s run's chunks under the log's zstd parameters and zstd's levels")
    args = p.parse_args(argv)
    if args.zstd:
        repeats = max(args.repeats, 5)
        r = compression_comparison(duration=args.duration, repeats=repeats)
        base_s, base_b = r["median_s"]["level 1"], r["bytes_out"]["level 1"]
        print(f"{r['chunks']} chunks, {r['bytes_in']} bytes of records, median of {repeats} interleaved:")
        for name, t in r["median_s"].items():
            print(f"  {name:<9} {t * 1e3:7.2f} ms  ({t / base_s:.2f}× level 1)  {r['bytes_out'][name]:>9} bytes"
                  f"  ({r['bytes_out'][name] / base_b:.2f}× level 1)")
        return 0
    if args.writers:
        r = writer_comparison(repeats=args.repeats)
        if r["counts"]["ours"] != r["counts"]["library"]:
            raise SystemExit(f"the two files differ: {r['counts']}")
        print(f"{r['ticks']} ticks of a twin AFIR run, median of {r['repeats']} (same messages in both files):")
        for name in ("ours", "library"):
            print(f"  {name:<8} {r['median_s'][name]:.3f} s  {r['per_tick_us'][name]:.1f} µs/tick  "
                  f"{r['bytes'][name]} bytes")
        print(f"  library / ours: {r['library_over_ours']:.2f}")
        return 0
    r = logging_overhead(scenario=args.scenario, duration=args.duration, repeats=args.repeats,
                         modes=[m.strip() for m in args.modes.split(",") if m.strip()])
    print(f"{r['scenario']}, {r['duration']:g} s simulated, best of {args.repeats}"
          " (wall; and CPU of the loop's thread):")
    c, cr = r["cpu"], r["cpu_ratio"]
    print(f"  bare loop             {r['bare_s']:.3f} s             cpu {c['bare']:.3f} s")
    print(f"  null recorder         {r['null_s']:.3f} s  ratio {r['null_ratio']:.2f}  cpu {c['null']:.3f} s"
          f"  ratio {cr['null']:.2f}  (the loop's hand-off: controller.state, ground truth)")
    for mode, t in r["logged_s"].items():
        print(f"  RunLogger {mode:<8}    {t:.3f} s  ratio {r['ratio'][mode]:.2f}  cpu {c[mode]:.3f} s"
              f"  ratio {cr[mode]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
