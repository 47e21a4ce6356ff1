"""Rendered frames into a run's MCAP log as `foxglove.CompressedImage` on /srarm/camera, for
Foxglove's Image panel.

  frames = CameraFrames(tmp_path, frame_id="front")
  frames.add(t_seconds, rgb)                             # JPEG-encoded as it comes; or frames.discard()
  frames.close()
  add_camera_topic("runs/sq/run.mcap", tmp_path)         # rewrites the log with the images
"""

from __future__ import annotations

import base64
import heapq
import io
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from PIL import Image

from srarm_twin.logs import foxglove
from srarm_twin.logs.reader import LogError

CAMERA_TOPIC = "/srarm/camera"
# foxglove.CompressedImage as foxglove/schemas defines it (schemas/jsonschema/CompressedImage.json)
COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": foxglove.time_schema("Timestamp of image"),
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format"},
    },
}


def compressed_image(t_ns: int, rgb: np.ndarray, *, frame_id: str, quality: int = 85) -> bytes:
    """One foxglove.CompressedImage message, JSON encoded: a JPEG of rgb (h, w, 3) uint8 at t_ns."""
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    return json.dumps({"timestamp": foxglove.stamp(t_ns), "frame_id": frame_id,
                       "data": base64.b64encode(buf.getvalue()).decode("ascii"), "format": "jpeg"}).encode()


class CameraFrames:
    """Image messages on CAMERA_TOPIC collected in a scratch MCAP file while a video renders
    (the scratch file is deleted by `discard()`, or after `add_camera_topic`)."""

    def __init__(self, path: str | Path, *, frame_id: str) -> None:
        self.path, self.frame_id = Path(path), frame_id
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.NONE)  # JPEG does not compress further
        self._writer.start(profile="", library="srarm-twin render")
        sid = self._writer.register_schema(COMPRESSED_IMAGE_SCHEMA["title"], "jsonschema",
                                           json.dumps(COMPRESSED_IMAGE_SCHEMA).encode())
        self._channel = self._writer.register_channel(CAMERA_TOPIC, "json", sid)
        self._closed = False
        self.count = 0

    def add(self, t: float, rgb: np.ndarray) -> None:
        """One frame at log time t, s."""
        t_ns = round(t * 1e9)
        self._writer.add_message(self._channel, t_ns, compressed_image(t_ns, rgb, frame_id=self.frame_id),
                                 t_ns, self.count)
        self.count += 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def discard(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)


def add_camera_topic(log_path: str | Path, frames_path: str | Path) -> Path:
    """Rewrite log_path with the image messages of frames_path (a `CameraFrames` file) merged in by
    log time, everything of the original kept but an earlier camera topic, and replace it
    atomically; frames_path is deleted. Returns log_path; LogError when it cannot."""
    log_path, frames_path = Path(log_path), Path(frames_path)
    tmp = log_path.with_name(f".{log_path.name}.{os.getpid()}.part")
    try:
        with open(log_path, "rb") as src, open(frames_path, "rb") as img, open(tmp, "wb") as dst:
            original, images = make_reader(src), make_reader(img)
            header = original.get_header()
            writer = Writer(dst, compression=CompressionType.ZSTD)
            writer.start(profile=header.profile, library=header.library)
            schemas: dict[tuple[int, int], int] = {}
            channels: dict[tuple[int, int], int] = {}
            image_topics = {c.topic for _s, c, _m in images.iter_messages(log_time_order=False)}

            def tagged(reader, source: int) -> Iterator[tuple[int, int, int, object, object, object]]:
                for k, (schema, channel, message) in enumerate(reader.iter_messages(log_time_order=True)):
                    if source == 0 and channel.topic in image_topics:
                        continue  # an earlier render's camera topic: replaced by this one
                    yield message.log_time, source, k, schema, channel, message

            for _t, source, _k, schema, channel, message in heapq.merge(tagged(original, 0), tagged(images, 1)):
                key = (source, channel.id)
                if key not in channels:
                    if schema is not None and (source, schema.id) not in schemas:
                        schemas[source, schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                    sid = 0 if schema is None else schemas[source, schema.id]
                    channels[key] = writer.register_channel(channel.topic, channel.message_encoding, sid,
                                                            dict(channel.metadata))
                writer.add_message(channels[key], message.log_time, message.data, message.publish_time,
                                   message.sequence)
            for meta in original.iter_metadata():
                writer.add_metadata(meta.name, dict(meta.metadata))
            for att in original.iter_attachments():
                writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
            writer.finish()
        os.replace(tmp, log_path)
    except Exception as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError | ValueError | RuntimeError | McapError):
            raise LogError(f"could not add the camera topic to {str(log_path)!r}: {exc}") from exc
        raise
    finally:
        frames_path.unlink(missing_ok=True)
    return log_path
