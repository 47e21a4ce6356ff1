"""--into-mcap: the frames land in the log as foxglove.CompressedImage, every original record kept."""

from __future__ import annotations

import base64
import io
import json
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image
from render_support import write_log

from srarm_twin.logs.reader import load_run
from srarm_twin.render.run import render_run
from srarm_twin.render.to_mcap import CAMERA_TOPIC


def _records(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        messages = [(c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data), s.name if s else None)
                    for s, c, m in reader.iter_messages(log_time_order=True)]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
    return messages, metadata, attachments


@pytest.fixture
def log(tmp_path):
    t = np.arange(0, 1.0, 1e-3)
    return write_log(tmp_path / "run.mcap", 0.8 * np.sin(2 * np.pi * t))


def test_frames_are_compressed_images_beside_every_original_record(log):
    before, meta_before, att_before = _records(log)
    render_run(log, log.with_suffix(".mp4"), fps=10, width=160, height=120, into_mcap=True, progress=False)
    after, meta_after, att_after = _records(log)

    kept = [m for m in after if m[0] != CAMERA_TOPIC]
    assert Counter(kept) == Counter(before)  # every message, byte for byte, same times and sequence
    assert meta_after == meta_before and att_after == att_before

    images = [m for m in after if m[0] == CAMERA_TOPIC]
    assert len(images) == 10
    assert {m[5] for m in images} == {"foxglove.CompressedImage"}
    for i, (_topic, log_time, _pub, _seq, data, _schema) in enumerate(images):
        msg = json.loads(data)
        assert set(msg) == {"timestamp", "frame_id", "data", "format"}
        assert log_time == round(i * 0.1 * 1e9)
        assert msg["timestamp"] == {"sec": log_time // 10**9, "nsec": log_time % 10**9}
        assert msg["format"] == "jpeg" and msg["frame_id"] == "front"
        image = Image.open(io.BytesIO(base64.b64decode(msg["data"])))
        assert image.format == "JPEG" and image.size == (160, 120)
    # the project's own reader still loads the rewritten log
    rewritten = load_run(log)
    assert len(rewritten.time(CAMERA_TOPIC)) == 10 and rewritten.recovery is None


def test_rendering_twice_replaces_the_camera_topic(log):
    for fps in (10, 5):
        render_run(log, log.with_suffix(".mp4"), fps=fps, width=160, height=120, into_mcap=True, progress=False)
    after, _, _ = _records(log)
    assert sum(1 for m in after if m[0] == CAMERA_TOPIC) == 5
    assert sorted(p.name for p in log.parent.iterdir()) == ["run.mcap", "run.mp4"]  # no scratch files
