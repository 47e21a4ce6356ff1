"""What is drawn over and under the 3D view: a heads-up text box and a strip chart, in place into
(h, w, 3) uint8 RGB arrays (Pillow for text and lines, numpy for the rest).

  hud = HeadsUp(height=480)
  hud.draw(frame, [("t", "12.35 s", WHITE), ("ref", "+72.0°  +4.000 V", BLUE)])
  chart = StripChart(640, 120, t, [("ref", ref_deg, BLUE), ("angle", q_deg, ORANGE)])
  chart.draw(frame[360:], t_now=12.35)
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

WHITE = (235, 235, 235)
GREY = (150, 155, 160)
ORANGE = (235, 140, 40)     # the link (material link_metal, lit)
BLUE = (80, 160, 255)       # the reference ghost
GREEN = (90, 220, 110)      # the compare ghost

Series = tuple[str, np.ndarray, tuple[int, int, int]]


@lru_cache(maxsize=8)
def font(size: int) -> ImageFont.ImageFont:
    """DejaVu Sans Mono (shipped with matplotlib, found without importing it) at size px;
    Pillow's own font if absent."""
    spec = importlib.util.find_spec("matplotlib")
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        try:
            return ImageFont.truetype(str(Path(folder) / "mpl-data" / "fonts" / "ttf" / "DejaVuSansMono.ttf"), size)
        except OSError:
            continue
    return ImageFont.load_default(size=size)


class HeadsUp:
    """Lines of "label value" text in a translucent dark box at the top left of the frame, as wide
    as the widest line drawn so far. height: frame height, px (the text scales with it). rows:
    lines at most. label_width: characters of the label column."""

    def __init__(self, height: int, *, rows: int = 6, label_width: int = 6) -> None:
        self.size = max(10, round(height / 32))
        self.font = font(self.size)
        self.pad = max(4, self.size // 2)
        self.line = round(self.size * 1.25)
        self.label_px = round(self.font.getlength("0" * label_width))
        self.rows = rows
        self.box_width = 0
        self._glyphs: dict[tuple[str, int], tuple[np.ndarray, int, int]] = {}
        self._advance: dict[str, float] = {}
        self._masks: dict[tuple, tuple[np.ndarray, int, int] | None] = {}

    def draw(self, frame: np.ndarray, lines: Sequence[tuple[str, str, tuple[int, int, int]]]) -> None:
        """Draw up to `rows` (label, value, rgb) lines into frame (h, w, 3) uint8, in place."""
        lines = lines[: self.rows]
        widest = max((self.text_length(value) for _, value, _ in lines), default=0.0)
        self.box_width = max(self.box_width, round(2 * self.pad + self.label_px + widest + self.size / 2))
        w = min(self.box_width, frame.shape[1])
        h = min(self.pad * 2 + self.line * len(lines), frame.shape[0])
        region = frame[:h, :w]
        region //= 2  # darken what is behind the box: the text reads on any scene, the arm shows through
        for i, (label, value, colour) in enumerate(lines):
            y = self.pad + i * self.line
            self._text(region, self.pad, y, label, colour)
            self._text(region, self.pad + self.label_px, y, value, WHITE)

    def text_length(self, text: str) -> float:
        """Advance of text, px: the sum of its characters' (the font has no kerning to speak of)."""
        total = 0.0
        for ch in text:
            if ch not in self._advance:
                self._advance[ch] = self.font.getlength(ch)
            total += self._advance[ch]
        return total

    def _glyph(self, ch: str, sub: int) -> tuple[np.ndarray, int, int]:
        """(coverage (h, w) uint8, dx, dy px from the pen) of ch drawn `sub`/64 px right of a pixel
        edge by `ImageDraw.text`, made once and kept."""
        key = (ch, sub)
        if key not in self._glyphs:
            m = 2 * self.size  # room for bearings on every side
            image = Image.new("L", (4 * self.size + m, 2 * self.size + m), 0)
            ImageDraw.Draw(image).text((m / 2 + sub / 64, m / 2), ch, font=self.font, fill=255)
            a = np.asarray(image)
            rows, cols = np.flatnonzero(a.any(axis=1)), np.flatnonzero(a.any(axis=0))
            if rows.size == 0:
                self._glyphs[key] = (np.zeros((0, 0), np.uint8), 0, 0)
            else:
                tile = a[rows[0]: rows[-1] + 1, cols[0]: cols[-1] + 1].copy()
                self._glyphs[key] = (tile, int(cols[0]) - m // 2, int(rows[0]) - m // 2)
        return self._glyphs[key]

    def _text(self, region: np.ndarray, x: float, y: int, text: str, colour: tuple[int, int, int]) -> None:
        """text at pen (x, y) px into region (h, w, 3) uint8 in colour, blended through its
        glyphs' coverage as Pillow blends (the glyphs of a line merged by their maximum)."""
        key = (text, x, y, region.shape[:2])
        if key not in self._masks:
            if len(self._masks) >= 256:  # labels and repeated values hit; a run's times do not
                self._masks.clear()
            self._masks[key] = self._coverage(region.shape[:2], x, y, text)
        if self._masks[key] is None:
            return
        mask, left, top = self._masks[key]
        m = mask[..., None].astype(np.uint16)
        box = region[top: top + mask.shape[0], left: left + mask.shape[1]]
        t = box * (255 - m) + np.asarray(colour, np.uint16) * m + 128  # Pillow's BLEND with DIV255 (< 2**16)
        box[...] = ((t >> 8) + t) >> 8

    def _coverage(self, shape: tuple[int, int], x: float, y: int, text: str) -> tuple[np.ndarray, int, int] | None:
        """(coverage (h, w) uint8, left, top px) of text at pen (x, y) in a region of shape
        (h, w), clipped to it; None where nothing of it falls inside."""
        h, w = shape
        placed = []  # (tile, left, top) of each glyph, clipped to the region
        for ch in text:
            ix = math.floor(x)
            tile, dx, dy = self._glyph(ch, round((x - ix) * 64))
            x += self._advance[ch] if ch in self._advance else self.text_length(ch)
            x0, y0 = ix + dx, y + dy
            cx, cy = max(x0, 0), max(y0, 0)
            x1, y1 = min(x0 + tile.shape[1], w), min(y0 + tile.shape[0], h)
            if x1 > cx and y1 > cy:
                placed.append((tile[cy - y0: y1 - y0, cx - x0: x1 - x0], cx, cy))
        if not placed:
            return None
        left, top = min(p[1] for p in placed), min(p[2] for p in placed)
        right = max(cx + t.shape[1] for t, cx, _ in placed)
        bottom = max(cy + t.shape[0] for t, _, cy in placed)
        mask = np.zeros((bottom - top, right - left), np.uint8)
        for tile, cx, cy in placed:
            target = mask[cy - top: cy - top + tile.shape[0], cx - left: cx - left + tile.shape[1]]
            np.maximum(target, tile, out=target)
        return mask, left, top


class StripChart:
    """Traces over the time span [t[0], t[-1]] with a cursor at the current time, drawn once bright
    and once dim (a frame copies the past from one, the future from the other). width, height:
    px. t: (n,) s. series: (label, values (n,), rgb); NaN values leave gaps. unit: of the value axis."""

    def __init__(self, width: int, height: int, t: np.ndarray, series: Sequence[Series], *, unit: str = "°") -> None:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or t.size < 2 or not t[-1] > t[0]:
            raise ValueError(f"a strip chart needs an increasing time axis of >= 2 samples, got shape {t.shape}")
        self.width, self.height = width, height
        self.t0, self.t1 = float(t[0]), float(t[-1])
        size = max(9, round(height / 9))
        text = font(size)
        self.left = round(text.getlength(f"-000{unit}") + size * 0.6)
        self.right = width - max(4, size // 2)
        top, bottom = max(3, size // 3), height - round(size * 1.4)
        self._plot_rows = min(height, bottom + max(2, size // 4))
        finite = [np.abs(v[np.isfinite(v)]) for _, v, _ in series if np.isfinite(v).any()]
        span = max((float(v.max()) for v in finite), default=1.0)
        limit = _nice_limit(span)

        def ypix(v: np.ndarray) -> np.ndarray:
            return top + (bottom - top) * (1 - (v + limit) / (2 * limit))

        bright = Image.new("RGB", (width, height), (22, 25, 30))
        draw = ImageDraw.Draw(bright)
        for v in (-limit, 0.0, limit):
            y = float(ypix(np.array(v)))
            draw.line([(self.left, y), (self.right, y)], fill=(55, 60, 68) if v else (80, 86, 95))
            draw.text((self.left - size * 0.3, y), f"{v:+.0f}{unit}" if v else f"0{unit}", font=text,
                      fill=GREY, anchor="rm")
        draw.text((self.left, height - 1), f"{self.t0:.1f} s", font=text, fill=GREY, anchor="ld")
        draw.text((self.right, height - 1), f"{self.t1:.1f} s", font=text, fill=GREY, anchor="rd")
        # traces: resampled at 2 points per pixel column (an envelope would hide nothing at this scale)
        n = 2 * (self.right - self.left)
        grid = np.linspace(self.t0, self.t1, n)
        xs = np.linspace(self.left, self.right, n)
        for _label, values, colour in series:
            v = np.interp(grid, t, np.asarray(values, dtype=float))
            ys = ypix(np.clip(v, -limit, limit))
            for run in _finite_runs(v):
                pts = list(zip(xs[run].tolist(), ys[run].tolist()))
                if len(pts) > 1:
                    draw.line(pts, fill=colour, width=max(1, height // 60))
        widths = [text.getlength(label) + size * 1.5 for label, _, _ in series]
        x = (self.left + self.right - sum(widths)) / 2  # legend along the bottom, between the times
        for (label, _, colour), w in zip(series, widths):
            draw.line([(x, height - size * 0.6), (x + size, height - size * 0.6)], fill=colour, width=2)
            draw.text((x + size * 1.2, height - 1), label, font=text, fill=colour, anchor="ld")
            x += w + size
        self._bright = np.asarray(bright).copy()
        self._dim = (self._bright.astype(np.uint16) * 2 // 5 + 10).astype(np.uint8)

    def x_of(self, t_now: float) -> int:
        """The cursor's pixel column at time t_now, s."""
        frac = (t_now - self.t0) / (self.t1 - self.t0)
        return int(round(self.left + min(max(frac, 0.0), 1.0) * (self.right - self.left)))

    def draw(self, region: np.ndarray, t_now: float) -> None:
        """Fill region (height, width, 3) uint8: the past bright, the future dim, a cursor at t_now."""
        x, rows = self.x_of(t_now), self._plot_rows
        region[:rows, :x] = self._bright[:rows, :x]
        region[:rows, x:] = self._dim[:rows, x:]
        region[rows:] = self._bright[rows:]  # the time labels and the legend stay bright
        region[:rows, max(x - 1, 0): x + 1] = WHITE


def _nice_limit(span: float) -> float:
    """The axis limit above span: 10, 20, 45, 90, 135, 180, 270, 360 ... (degrees read well)."""
    for limit in (5, 10, 20, 45, 90, 135, 180, 270, 360):
        if span <= limit * 1.0001:
            return float(limit)
    return float(np.ceil(span / 180) * 180)


def _finite_runs(v: np.ndarray) -> list[slice]:
    """Slices of consecutive finite values."""
    ok = np.isfinite(v)
    edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(np.int8)))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])]
