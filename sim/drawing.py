"""Drawing on video frames in place: an ``(H, W, 3)`` uint8 array, pixel coordinates
(column, row; continuous, pixel ``i`` covers ``[i, i+1)``), clipped to the frame.

- :func:`draw_disc`, :func:`draw_ring`, :func:`draw_line`, :func:`draw_polygon` (convex),
  :func:`draw_rect`, :func:`shade_rect` (blended), :func:`draw_points` (squares);
- :func:`draw_text` — a caption strip across the top, in pillow's built-in font;
- :func:`weight_colors` — blue (light) to red (heavy), for particle clouds;
- :func:`hull` — the convex hull of projected points (a box's outline from above).

A pixel is set when its centre lies inside the shape: the same shape gives the same pixels.
"""

from __future__ import annotations

import math

import numpy as np


def _cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def hull(pts: np.ndarray) -> np.ndarray:
    """The convex hull of 2-D points, counter-clockwise (monotone chain)."""
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(points):
        out: list = []
        for p in points:
            while len(out) >= 2 and _cross(out[-1] - out[-2], p - out[-2]) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]
    return np.array(half(pts) + half(pts[::-1]))


def _box(frame: np.ndarray, lo_x: float, lo_y: float, hi_x: float, hi_y: float):
    h, w = frame.shape[:2]
    x0, y0 = max(0, math.floor(lo_x)), max(0, math.floor(lo_y))
    x1, y1 = min(w, math.ceil(hi_x) + 1), min(h, math.ceil(hi_y) + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    # open grids (a row of x, a column of y) that broadcast to the box: the same numbers as a full
    # mesh, without building one per primitive
    xs = np.arange(x0, x1, dtype=np.float64)[None, :] + 0.5
    ys = np.arange(y0, y1, dtype=np.float64)[:, None] + 0.5
    return (slice(y0, y1), slice(x0, x1)), xs, ys


def draw_disc(frame: np.ndarray, centre, radius: float, color) -> None:
    """Fills the pixels whose centres lie within ``radius`` of ``centre`` (in place)."""
    cx, cy = float(centre[0]), float(centre[1])
    box = _box(frame, cx - radius, cy - radius, cx + radius, cy + radius)
    if box is not None:
        sl, xs, ys = box
        frame[sl][(xs - cx) ** 2 + (ys - cy) ** 2 <= radius * radius] = color


def draw_ring(frame: np.ndarray, centre, radius: float, color, width: float = 1.0) -> None:
    """Draws a circle's outline ``width`` pixels wide inside ``radius`` (in place)."""
    cx, cy = float(centre[0]), float(centre[1])
    box = _box(frame, cx - radius, cy - radius, cx + radius, cy + radius)
    if box is not None:
        sl, xs, ys = box
        d2 = (xs - cx) ** 2 + (ys - cy) ** 2
        frame[sl][(d2 <= radius * radius) & (d2 >= max(0.0, radius - width) ** 2)] = color


def draw_line(frame: np.ndarray, a, b, color, width: float = 1.0) -> None:
    """Sets the pixels whose centres lie within ``width / 2`` of the segment ``a``–``b`` (in place)."""
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    half = max(0.5, width / 2)
    box = _box(frame, min(ax, bx) - half, min(ay, by) - half, max(ax, bx) + half, max(ay, by) + half)
    if box is None:
        return
    sl, xs, ys = box
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = np.clip(((xs - ax) * dx + (ys - ay) * dy) / n2, 0.0, 1.0) if n2 > 0 else np.zeros_like(xs)
    frame[sl][(xs - ax - t * dx) ** 2 + (ys - ay - t * dy) ** 2 <= half * half] = color


def draw_polygon(frame: np.ndarray, pts: np.ndarray, color) -> None:
    """Fills a convex polygon given counter-clockwise or clockwise (in place)."""
    if len(pts) < 3:
        return
    box = _box(frame, pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
    if box is None:
        return
    sl, xs, ys = box
    sign = float(np.sign(_cross(pts[1] - pts[0], pts[2] - pts[0]))) or 1.0
    inside = np.ones((ys.shape[0], xs.shape[1]), dtype=bool)
    for p, q in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        inside &= sign * ((q[0] - p[0]) * (ys - p[1]) - (q[1] - p[1]) * (xs - p[0])) >= 0
    frame[sl][inside] = color


def draw_rect(frame: np.ndarray, x0: float, y0: float, x1: float, y1: float, color) -> None:
    """Fills the axis-aligned rectangle of pixel centres in ``[x0, x1] × [y0, y1]`` (in place)."""
    box = _box(frame, min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    if box is not None:
        sl, xs, ys = box
        frame[sl][(xs >= min(x0, x1)) & (xs <= max(x0, x1)) & (ys >= min(y0, y1)) & (ys <= max(y0, y1))] = color


def shade_rect(frame: np.ndarray, x0: float, y0: float, x1: float, y1: float, color, alpha: float) -> None:
    """Blends ``color`` over the rectangle's pixels with opacity ``alpha`` in [0, 1] (in place)."""
    box = _box(frame, min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
    if box is None or alpha <= 0:
        return
    sl, xs, ys = box
    inside = (xs >= min(x0, x1)) & (xs <= max(x0, x1)) & (ys >= min(y0, y1)) & (ys <= max(y0, y1))
    region = frame[sl]
    mixed = (1.0 - alpha) * region[inside] + alpha * np.asarray(color, dtype=np.float64)
    region[inside] = np.clip(np.round(mixed), 0, 255).astype(np.uint8)


def draw_points(frame: np.ndarray, uv: np.ndarray, colors: np.ndarray, size: int = 1) -> None:
    """Squares of ``size`` pixels at ``uv`` (``(n, 2)`` pixel coordinates), each its colour (``(n, 3)``
    uint8); later points cover earlier ones, points outside the frame are dropped (in place)."""
    h, w = frame.shape[:2]
    base = np.floor(np.asarray(uv, dtype=np.float64)).astype(np.int64) - (size - 1) // 2
    offs = np.arange(size)
    # every pixel of every square, point by point: (n, dy, dx) flattened
    x = (base[:, 0, None, None] + offs[None, None, :]).repeat(size, axis=1).ravel()
    y = (base[:, 1, None, None] + offs[None, :, None]).repeat(size, axis=2).ravel()
    who = np.repeat(np.arange(len(base)), size * size)
    ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    # numpy leaves the order of repeated writes in an assignment open, but ufunc.at applies every one:
    # each pixel takes the latest point that covers it
    top = np.full(h * w, -1, dtype=np.int64)
    np.maximum.at(top, y[ok] * w + x[ok], who[ok])
    hit = np.flatnonzero(top >= 0)
    frame[hit // w, hit % w] = np.asarray(colors)[top[hit]]  # any frame, a view too


def weight_colors(weights: np.ndarray) -> np.ndarray:
    """``(n, 3)`` uint8: blue for the lightest weights to red for the heaviest (relative to the max)."""
    w = np.asarray(weights, dtype=np.float64)
    top = w.max() if w.size else 0.0
    r = w / top if top > 0 else np.zeros_like(w)
    rgb = np.column_stack([40 + 215 * r, 60 + 40 * (1 - r), 255 * (1 - r)])
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


_FONT_CACHE: dict = {}


def draw_text(frame: np.ndarray, text: str, *, height: int | None = None,
              color=(255, 255, 255), background=(0, 0, 0)) -> None:
    """A caption strip across the top of ``frame`` (in place), with pillow's built-in font;
    strips are cached by text and size, since a caption usually stays for many frames."""
    h, w = frame.shape[:2]
    strip_h = height or max(10, h // 14)
    key = (text, w, strip_h, tuple(color), tuple(background))
    strip = _FONT_CACHE.get(key)
    if strip is None:
        from PIL import Image, ImageDraw, ImageFont
        img = Image.new("RGB", (w, strip_h), tuple(background))
        try:
            font = ImageFont.load_default(size=max(8, int(strip_h * 0.75)))
        except TypeError:  # pillow < 10.1: one bitmap size
            font = ImageFont.load_default()
        ImageDraw.Draw(img).text((max(2, strip_h // 4), strip_h // 2), text, fill=tuple(color), font=font,
                                 anchor="lm")
        strip = np.asarray(img, dtype=np.uint8)
        if len(_FONT_CACHE) > 256:
            _FONT_CACHE.clear()
        _FONT_CACHE[key] = strip
    frame[:strip_h] = strip[: min(strip_h, h)]
