"""H.264 MP4 from RGB frames with PyAV (libx264, yuv420p: plays in any browser).

  with VideoWriter("run.mp4", width=640, height=480, fps=30) as video:
      for rgb in frames:                  # (480, 640, 3) uint8
          video.write(rgb)
"""

from __future__ import annotations

import os
from contextlib import AbstractContextManager, suppress
from fractions import Fraction
from pathlib import Path

import numpy as np


class VideoError(RuntimeError):
    """The video cannot be encoded (no H.264 encoder, bad size, unwritable place)."""


def h264_encoder() -> str:
    """The name of an H.264 encoder PyAV offers here (libx264, else another h264 encoder)."""
    import av

    for name in ("libx264", "libopenh264", "h264"):
        if name in av.codecs_available:
            try:
                codec = av.codec.Codec(name, "w")
            except (ValueError, av.error.FFmpegError):
                continue
            if codec.is_encoder:
                return name
    raise VideoError("this PyAV build has no H.264 encoder; install a PyAV wheel from PyPI "
                     "(pip install av), whose FFmpeg includes libx264")


class VideoWriter(AbstractContextManager):
    """Writes frames to an MP4 (moov atom first), as a hidden temporary renamed onto path when
    closed normally and deleted on an exception; a context manager. width, height: px, even.
    fps: frames per second. crf: x264 quality (lower is better). preset: x264 speed preset.
    threads: x264 threads (1: the same bytes every time)."""

    def __init__(self, path: str | Path, *, width: int, height: int, fps: float = 30,
                 crf: int = 21, preset: str = "ultrafast", threads: int = 1) -> None:
        import av

        if width % 2 or height % 2 or width < 16 or height < 16:
            raise VideoError(f"H.264 (yuv420p) needs an even width and height of at least 16 px, got {width}×{height}")
        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".m4v", ".mov"):
            raise VideoError(f"the video is an MP4: give a path ending in .mp4, got {str(self.path)!r}")
        if not self.path.parent.is_dir():
            raise VideoError(f"folder {str(self.path.parent)!r} for the video does not exist")
        self.rate = Fraction(fps).limit_denominator(1001)  # fps: 1..240, checked by RenderOptions
        self.width, self.height = width, height
        self.frames = 0
        encoder = h264_encoder()
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.part")
        try:
            self._container = av.open(str(self._tmp), "w", format="mp4", options={"movflags": "+faststart"})
        except (OSError, av.error.FFmpegError) as exc:
            raise VideoError(f"cannot write {str(self.path)!r}: {exc}") from None
        try:
            self._stream = self._container.add_stream(encoder, rate=self.rate)
            self._stream.width, self._stream.height = width, height
            self._stream.pix_fmt = "yuv420p"
            if encoder == "libx264":
                self._stream.options = {"crf": str(crf), "preset": preset, "threads": str(threads)}
        except BaseException:
            self._container.close()
            self._tmp.unlink(missing_ok=True)
            raise
        self._time_base = 1 / self.rate
        self._done = False

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame, (height, width, 3) uint8 RGB."""
        import av

        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise VideoError(f"frame must be ({self.height}, {self.width}, 3) uint8, got {rgb.shape} {rgb.dtype}")
        # converted here rather than inside encode(): the same bitstream for less CPU
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
        frame.pts = self.frames
        frame.time_base = self._time_base
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder, finish the file and move it onto path; harmless twice."""
        if not self._done:
            self._done = True
            try:
                for packet in self._stream.encode():
                    self._container.mux(packet)
                self._container.close()
                os.replace(self._tmp, self.path)
            except BaseException:
                self._tmp.unlink(missing_ok=True)
                raise
        return self.path

    def abort(self) -> None:
        """Drop the partial file (the target is left as it was)."""
        if not self._done:
            self._done = True
            with suppress(Exception):  # the file is being thrown away
                self._container.close()
            self._tmp.unlink(missing_ok=True)

    def __exit__(self, exc_type, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
