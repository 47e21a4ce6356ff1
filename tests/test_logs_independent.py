"""A twin run's log read by readers that share no code with the writer.

1. A from-the-spec MCAP parser written here (https://mcap.dev/spec: magic, record framing,
   chunks decompressed with zstandard, CRCs, message indexes, summary, summary offsets,
   footer CRC), independent of both the `mcap` library and srarm_twin; every message is
   validated against its channel's registered JSON schema with `jsonschema`.
2. The official `mcap` Python library's indexed reader (summary, chunk indexes, CRCs on).
3. The TypeScript `@mcap/core` reader under node, when it is installed (skipped otherwise:
   tests never download anything).
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import zstandard

from srarm_twin.experiments.experiment import RunConfig, run_experiment

MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("indep")
    outcome = run_experiment(RunConfig(scenario="square", duration=2.5, seed=2, out=out, plots=False,
                                       command_line="test"))
    return outcome.log_path


# --------------------------------------------------------------------------- the spec, by hand
def _str(b: bytes, i: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", b, i)
    return b[i + 4:i + 4 + n].decode(), i + 4 + n


def _bytes4(b: bytes, i: int) -> tuple[bytes, int]:
    (n,) = struct.unpack_from("<I", b, i)
    return b[i + 4:i + 4 + n], i + 4 + n


def _map(b: bytes, i: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", b, i)
    end, out, i = i + 4 + n, {}, i + 4
    while i < end:
        k, i = _str(b, i)
        v, i = _str(b, i)
        out[k] = v
    return out, end


def _records(b: bytes, start: int, stop: int):
    i = start
    while i < stop:
        op, n = struct.unpack_from("<BQ", b, i)
        yield i, op, b[i + 9:i + 9 + n]
        i += 9 + n
    assert i == stop, "records overrun their section"


def parse(path: Path) -> dict:
    data = path.read_bytes()
    assert data[:8] == MAGIC and data[-8:] == MAGIC
    # footer: the last record before the closing magic (opcode 0x02, length 20)
    footer_at = len(data) - 8 - 29
    op, n = struct.unpack_from("<BQ", data, footer_at)
    assert (op, n) == (0x02, 20)
    summary_start, offsets_start, summary_crc = struct.unpack_from("<QQI", data, footer_at + 9)
    assert summary_crc == zlib.crc32(data[summary_start:footer_at + 9 + 16]), "footer summary CRC"
    out = {"schemas": {}, "channels": {}, "messages": [], "metadata": {}, "attachments": {}, "chunks": [],
           "indexes": {}}
    # data section: header first
    recs = list(_records(data, 8, summary_start))
    assert recs[0][1] == 0x01, "the first record is the header"
    assert recs[-1][1] == 0x0F, "the data section ends with DataEnd"
    (data_crc,) = struct.unpack_from("<I", recs[-1][2], 0)
    assert data_crc in (0, zlib.crc32(data[:recs[-1][0]])), "data section CRC"
    for at, op, body in recs:
        if op == 0x03:
            (sid,) = struct.unpack_from("<H", body, 0)
            name, i = _str(body, 2)
            enc, i = _str(body, i)
            sdata, _ = _bytes4(body, i)
            out["schemas"][sid] = (name, enc, sdata)
        elif op == 0x04:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, i = _str(body, 4)
            enc, i = _str(body, i)
            out["channels"][cid] = (topic, enc, sid)
        elif op == 0x06:
            t0, t1, size, crc = struct.unpack_from("<QQQI", body, 0)
            comp, i = _str(body, 28)
            (clen,) = struct.unpack_from("<Q", body, i)
            raw = body[i + 8:i + 8 + clen]
            inner = zstandard.ZstdDecompressor().decompress(raw, max_output_size=size) if comp == "zstd" else raw
            assert len(inner) == size and zlib.crc32(inner) == crc, "chunk size and CRC"
            offsets = {}
            for j, iop, ibody in _records(inner, 0, len(inner)):
                assert iop == 0x05, f"only messages in our chunks, got opcode {iop:#x}"
                cid, seq, lt, pt = struct.unpack_from("<HIQQ", ibody, 0)
                assert lt == pt and t0 <= lt <= t1
                out["messages"].append((cid, lt, ibody[22:]))
                offsets.setdefault(cid, []).append((lt, j))
            out["chunks"].append((at, t0, t1, offsets))
        elif op == 0x07:
            (cid,) = struct.unpack_from("<H", body, 0)
            (nbytes,) = struct.unpack_from("<I", body, 2)
            pairs = sorted(struct.unpack_from(f"<{nbytes // 8}Q", body, 6)[k:k + 2]
                           for k in range(0, nbytes // 8, 2))
            assert pairs == sorted(out["chunks"][-1][3][cid]), "message index matches the chunk"
            out["indexes"][(len(out["chunks"]) - 1, cid)] = at
        elif op == 0x0C:
            name, i = _str(body, 0)
            out["metadata"][name], _ = _map(body, i)
        elif op == 0x09:
            _lt, _ct = struct.unpack_from("<QQ", body, 0)
            name, i = _str(body, 16)
            _media, i = _str(body, i)
            (alen,) = struct.unpack_from("<Q", body, i)
            payload = body[i + 8:i + 8 + alen]
            (acrc,) = struct.unpack_from("<I", body, i + 8 + alen)
            assert acrc in (0, zlib.crc32(body[:i + 8 + alen]))
            out["attachments"][name] = payload
    # summary: statistics and chunk indexes must agree with what the data section holds
    groups = {}
    for _, op, body in _records(data, offsets_start, footer_at):
        assert op == 0x0E
        gop, gstart, glen = struct.unpack_from("<BQQ", body, 0)
        groups[gop] = (gstart, glen)
    for gop, (gstart, glen) in groups.items():
        assert all(op == gop for _, op, _ in _records(data, gstart, gstart + glen)), "summary offset groups"
    stats = [body for _, op, body in _records(data, summary_start, offsets_start) if op == 0x0B]
    assert len(stats) == 1
    msg_count, schemas, channels, atts, metas, chunks = struct.unpack_from("<QHIIII", stats[0], 0)
    assert msg_count == len(out["messages"]) and chunks == len(out["chunks"])
    assert (schemas, channels, atts, metas) == (len(out["schemas"]), len(out["channels"]),
                                                len(out["attachments"]), len(out["metadata"]))
    chunk_starts = [struct.unpack_from("<QQQ", body, 0)[2]
                    for _, op, body in _records(data, summary_start, offsets_start) if op == 0x08]
    assert chunk_starts == [c[0] for c in out["chunks"]], "chunk indexes point at the chunks"
    return out


def test_every_message_decodes_against_its_registered_schema(log):
    parsed = parse(log)
    validators = {}
    for sid, (name, enc, sdata) in parsed["schemas"].items():
        assert enc == "jsonschema"
        schema = json.loads(sdata)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema.get("title") == name
        validators[sid] = jsonschema.Draft202012Validator(schema)
    counts: dict[str, int] = {}
    for cid, _, payload in parsed["messages"]:
        topic, enc, sid = parsed["channels"][cid]
        assert enc == "json"
        validators[sid].validate(json.loads(payload))
        counts[topic] = counts.get(topic, 0) + 1
    n = 2500
    assert counts == {"/srarm/reference": n, "/srarm/measurement": n, "/srarm/command": n + 1,
                      "/srarm/controller": n, "/srarm/twin": n, "/srarm/transform": n,
                      "/srarm/transform_true": n, "/srarm/scene": 3, "/srarm/event": 1}
    names = {parsed["channels"][c][0]: parsed["schemas"][parsed["channels"][c][2]][0] for c in parsed["channels"]}
    assert names["/srarm/transform"] == "foxglove.FrameTransform"
    assert names["/srarm/scene"] == "foxglove.SceneUpdate"
    assert {"srarm", "srarm.log"} <= set(parsed["metadata"]) and "srarm.xml" in parsed["attachments"]


def test_log_times_are_whole_ticks_and_one_message_per_topic_per_tick(log):
    parsed = parse(log)
    by_topic: dict[str, list[int]] = {}
    for cid, lt, _ in parsed["messages"]:
        by_topic.setdefault(parsed["channels"][cid][0], []).append(lt)
    ticks = np.arange(2500) * 1_000_000
    for topic in ("/srarm/reference", "/srarm/measurement", "/srarm/controller", "/srarm/twin", "/srarm/transform"):
        assert np.array_equal(by_topic[topic], ticks), topic
    assert by_topic["/srarm/command"] == list(ticks) + [2500 * 1_000_000]


def test_the_official_mcap_reader_agrees(log):
    from mcap.reader import make_reader

    parsed = parse(log)
    with open(log, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(parsed["messages"])
        theirs = [(m.channel_id, m.log_time, bytes(m.data)) for _, _, m in reader.iter_messages(log_time_order=False)]
        assert [m.name for m in reader.iter_metadata()] and [a.name for a in reader.iter_attachments()] == ["srarm.xml"]
    assert theirs == parsed["messages"]


NODE_SCRIPT = r"""
const fs = require("fs");
const { McapIndexedReader } = require("@mcap/core");
let zstd; try { zstd = require("@foxglove/wasm-zstd"); } catch (e) { zstd = null; }
(async () => {
  const buf = fs.readFileSync(process.argv[2]);
  const readable = { size: async () => BigInt(buf.length),
                     read: async (o, n) => buf.subarray(Number(o), Number(o) + Number(n)) };
  if (zstd) await zstd.isLoaded;
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: zstd ? {
    zstd: (data, size) => zstd.decompress(data, Number(size)) } : {} });
  let n = 0;
  for await (const m of reader.readMessages()) { JSON.parse(new TextDecoder().decode(m.data)); n++; }
  console.log(n);
})().catch((e) => { console.error(String(e)); process.exit(1); });
"""


def test_typescript_mcap_core_reads_it_when_installed(log, tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    probe = subprocess.run([node, "-e", "require.resolve('@mcap/core'); require.resolve('@foxglove/wasm-zstd')"],
                           capture_output=True, cwd=tmp_path)
    if probe.returncode != 0:
        pytest.skip("@mcap/core and @foxglove/wasm-zstd are not installed for node (npm install them to run this)")
    script = tmp_path / "read.js"
    script.write_text(NODE_SCRIPT)
    done = subprocess.run([node, str(script), str(log)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.strip()) == len(parse(log)["messages"])
