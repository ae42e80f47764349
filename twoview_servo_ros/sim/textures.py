"""Procedural textures for the simulator: numpy only, deterministic from a generator.

TinyRenderer samples textures with the nearest texel and no mipmaps, so fine repetitive noise
aliases and matches badly across a change of distance. These textures are built instead from
distinctive shapes (ellipses, convex polygons, rings, bars, crosses and rows of text-like glyphs)
at several scales, painted largest first so that every scale stays visible: a view from far away
still finds the big shapes, a close view the small ones. Edges are anti-aliased from a signed
distance so that a magnified texel edge does not make a staircase of spurious corners.

Images are (H, W, 3) uint8 RGB with row 0 at the top; :func:`write_png` writes them for
``loadTexture`` (whose UV origin is the image's bottom-left corner, OpenGL style).
"""
from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

_LUMA = np.array([0.299, 0.587, 0.114], np.float32)
# shape kinds (ellipse, polygon, ring, bar, cross, holed square): cumulative probabilities
_KIND_CDF = np.cumsum([0.24, 0.30, 0.12, 0.14, 0.10])
_STROKES = (0.0, math.pi / 2.0, math.pi / 4.0, -math.pi / 4.0)  # glyph stroke directions


def write_png(path: str | Path, image: np.ndarray, level: int = 6) -> None:
    """Write an (H, W, 3) uint8 RGB image as an 8-bit PNG (stdlib zlib at ``level``)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f'expected an (H, W, 3) image, got shape {img.shape}')
    h, w, _ = img.shape
    # Each scanline starts with filter byte 0 (None).
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * 3)], axis=1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data) & 0xFFFFFFFF
        return struct.pack('>I', len(data)) + tag + data + struct.pack('>I', crc)

    header = struct.pack('>IIBBBBB', w, h, 8, 2, 0, 0, 0)
    data = (b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', header)
            + chunk(b'IDAT', zlib.compress(raw.tobytes(), level)) + chunk(b'IEND', b''))
    Path(path).write_bytes(data)


def _colour(rng: np.random.Generator) -> np.ndarray:
    """A random colour, shape (3,), whose luminance is spread over the whole range.

    Detectors work on grey levels, so the luminance (not the hue) is what must contrast.
    """
    base = rng.uniform(0.05, 1.0, 3).astype(np.float32)
    target = rng.uniform(0.03, 0.97)
    c = base * (target / float(base @ _LUMA))
    return np.clip(c, 0.0, 1.0)


def _blend(img: np.ndarray, x0: int, y0: int, dist: np.ndarray, colour: np.ndarray) -> None:
    """Paint ``colour`` where the signed distance ``dist`` (h, w) in px is negative.

    The one-pixel ramp ``0.5 - dist`` is the anti-aliasing; ``(x0, y0)`` is the window's corner.
    """
    h, w = dist.shape
    a = np.clip(0.5 - dist, 0.0, 1.0)[..., None]
    win = img[y0:y0 + h, x0:x0 + w]
    win += a * (colour - win)


def _window(img: np.ndarray, cx: float, cy: float, r: float
            ) -> tuple[int, int, np.ndarray, np.ndarray] | None:
    """Pixel grid of the square window of half-size ``r`` around (cx, cy), clipped to ``img``.

    Returns ``(x0, y0, X, Y)`` with X (1, w) and Y (h, 1) the pixel-centre coordinates relative
    to (cx, cy), which broadcast to the window's (h, w); or None if the window is empty.
    """
    H, W = img.shape[:2]
    x0, x1 = max(0, int(cx - r - 1)), min(W, int(cx + r + 2))
    y0, y1 = max(0, int(cy - r - 1)), min(H, int(cy + r + 2))
    if x1 <= x0 or y1 <= y0:
        return None
    X = (np.arange(x0, x1, dtype=np.float32) + np.float32(0.5 - cx))[None, :]
    Y = (np.arange(y0, y1, dtype=np.float32) + np.float32(0.5 - cy))[:, None]
    return x0, y0, X, Y


def _sd_polygon(X: np.ndarray, Y: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Signed distance (exact inside, a lower bound outside) to a convex polygon (n, 2)."""
    if _area(verts) > 0.0:
        verts = verts[::-1]  # the normal below points outward for negative signed area
    d = np.full((Y.shape[0], X.shape[1]), -np.inf, np.float32)
    n = len(verts)
    for i in range(n):
        (ax, ay), (bx, by) = verts[i], verts[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        norm = math.hypot(ex, ey) or 1.0
        d = np.maximum(d, ((X - ax) * -ey + (Y - ay) * ex) / norm)
    return d


def _sd_bar(X: np.ndarray, Y: np.ndarray, half_len: float, half_w: float,
            theta: float) -> np.ndarray:
    """Signed distance to a rotated rectangle centred at the origin."""
    c, s = math.cos(theta), math.sin(theta)
    u, v = np.abs(X * c + Y * s) - half_len, np.abs(-X * s + Y * c) - half_w
    uo, vo = np.maximum(u, 0.0), np.maximum(v, 0.0)
    return np.sqrt(uo * uo + vo * vo) + np.minimum(np.maximum(u, v), 0.0)


def _local_colour(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float,
                  contrast: float) -> np.ndarray:
    """A random colour pulled towards the image's colour at (cx, cy): contrast 1 is a free
    random colour, 0 the colour already there."""
    H, W = img.shape[:2]
    under = img[min(H - 1, max(0, int(cy))), min(W - 1, max(0, int(cx)))]
    return under + contrast * (_colour(rng) - under)


def _paint_shape(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float,
                 size: float, contrast: float = 1.0) -> None:
    """Paint one random shape of diameter about ``size`` px centred at (cx, cy)."""
    colour = _local_colour(img, rng, cx, cy, contrast)
    r = size / 2.0
    kind = int(np.searchsorted(_KIND_CDF, rng.random(), side='right'))
    win = _window(img, cx, cy, r)
    if win is None:
        return
    x0, y0, X, Y = win
    theta = rng.uniform(0.0, math.pi)
    if kind == 0:  # ellipse
        a, b = r, r * rng.uniform(0.45, 1.0)
        c, s = math.cos(theta), math.sin(theta)
        u, v = X * c + Y * s, -X * s + Y * c
        dist = (np.sqrt((u / a) ** 2 + (v / b) ** 2) - 1.0) * b
    elif kind == 1:  # convex polygon: points on an ellipse, sorted by angle
        n = int(rng.integers(3, 8))
        ang = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
        if np.max(np.diff(np.r_[ang, ang[0] + 2.0 * math.pi])) > 0.8 * math.pi:
            ang = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        stretch = rng.uniform(0.5, 1.0)
        pts = np.stack([np.cos(ang) * r, np.sin(ang) * r * stretch], axis=1)
        c, s = math.cos(theta), math.sin(theta)
        pts = pts @ np.array([[c, s], [-s, c]], np.float32)
        dist = _sd_polygon(X, Y, pts)
    elif kind == 2:  # ring
        r0 = r * rng.uniform(0.55, 0.85)
        dist = np.abs(np.hypot(X, Y) - r0) - max(1.0, (r - r0))
    elif kind == 3:  # bar
        dist = _sd_bar(X, Y, r, max(1.0, r * rng.uniform(0.12, 0.3)), theta)
    elif kind == 4:  # cross or L of two bars
        hw = max(1.0, r * rng.uniform(0.12, 0.25))
        dist = np.minimum(_sd_bar(X, Y, r, hw, theta),
                          _sd_bar(X, Y, r * rng.uniform(0.4, 1.0), hw,
                                  theta + math.pi / 2.0))
    else:  # filled square with a hole: a corner-rich blob
        outer = _sd_bar(X, Y, r * 0.8, r * 0.8 * rng.uniform(0.6, 1.0), theta)
        inner = _sd_bar(X, Y, r * 0.3, r * 0.3, theta + rng.uniform(0.0, 1.0))
        dist = np.maximum(outer, -inner)
    _blend(img, x0, y0, dist.astype(np.float32), colour)


def _area(pts: np.ndarray) -> float:
    """Signed area of a polygon (n, 2) by the shoelace formula."""
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _paint_glyphs(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float,
                  height: float, contrast: float = 1.0) -> None:
    """A row of 2-6 text-like glyphs (1-3 strokes each) of cap height ``height`` px."""
    colour = _local_colour(img, rng, cx, cy, contrast)
    n = int(rng.integers(2, 7))
    cell = 0.7 * height
    hw = max(0.8, 0.09 * height)
    theta = (math.pi / 2.0) * int(rng.integers(2)) + rng.uniform(-0.3, 0.3)
    c, s = math.cos(theta), math.sin(theta)
    r = 0.5 * max(n * cell, height) + hw
    win = _window(img, cx, cy, r)
    if win is None:
        return
    x0, y0, X, Y = win
    U, V = X * c + Y * s, -X * s + Y * c  # along / across the text line
    dist = np.full((Y.shape[0], X.shape[1]), np.inf, np.float32)
    for k in range(n):
        gx = (k - (n - 1) / 2.0) * cell
        for _ in range(int(rng.integers(1, 4))):
            # strokes: vertical, horizontal or diagonal, at a random place within the cell
            t = _STROKES[int(rng.integers(4))]
            ln = height * (0.5 if t == 0.0 else rng.uniform(0.2, 0.35))
            ox = gx + rng.uniform(-0.2, 0.2) * cell
            oy = rng.uniform(-0.25, 0.25) * height if t != 0.0 else 0.0
            dist = np.minimum(dist, _sd_bar(U - ox, V - oy, ln, hw, t))
    _blend(img, x0, y0, dist, colour)


def multiscale_texture(rng: np.random.Generator, width_px: int, height_px: int,
                       px_per_m: float, min_size_m: float, max_size_m: float, *,
                       base_coverage: float = 1.6, octave_coverage: float = 0.35,
                       glyph_coverage: float = 0.06, contrast_decay: float = 1.0
                       ) -> np.ndarray:
    """A texture of random shapes at every octave from ``max_size_m`` down to ``min_size_m``.

    The largest octave tiles the whole image (``base_coverage`` times its area); each smaller
    octave covers only ``octave_coverage`` of it, so the larger shapes stay mostly visible.
    Each octave's contrast against what lies under it is ``contrast_decay`` times the previous
    one's: below 1, a far view (where the small shapes alias into noise without mipmaps) sees
    mostly the big shapes, as with natural images' falling spectrum.
    Returns an (height_px, width_px, 3) uint8 RGB image.
    """
    img = np.empty((height_px, width_px, 3), np.float32)
    img[:] = _colour(rng)
    area = float(width_px * height_px)
    size = max_size_m * px_per_m
    min_px = max(3.0, min_size_m * px_per_m)
    coverage, contrast = base_coverage, 1.0
    while size >= min_px * 0.99:
        # shapes of diameter s cover about 0.5 s^2 each (ellipses, polygons, bars mixed)
        n = int(round(coverage * area / (0.5 * size * size)))
        sizes = size * np.exp(rng.uniform(-0.35, 0.35, n))
        xs, ys = rng.uniform(0, width_px, n), rng.uniform(0, height_px, n)
        for s, x, y in zip(sizes, xs, ys):
            _paint_shape(img, rng, x, y, s, contrast)
        if glyph_coverage > 0.0 and size <= 8.0 * min_px:
            # text-like marks live at the small scales only, as on real posters and signs
            g = int(round(glyph_coverage * area / (2.0 * size * size)))
            for x, y in zip(rng.uniform(0, width_px, g), rng.uniform(0, height_px, g)):
                _paint_glyphs(img, rng, x, y, size, contrast)
        size /= 2.0
        coverage = octave_coverage
        contrast *= contrast_decay
    return np.round(img * 255.0).astype(np.uint8)
