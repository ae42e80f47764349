"""Textures made of real photographs: scikit-image's bundled sample images as posters.

The procedural textures (:mod:`.textures`) are clean shapes on flat colours; a real wall
carries photographs, print and worn surfaces, whose corners are soft and whose spectrum falls
off like a natural image's. :class:`PhotoTexturer` covers a surface with a collage of such
images: rows of rectangular posters, each a crop of one of :data:`PHOTOS` (the sample
photographs shipped inside the scikit-image wheel: nothing is downloaded), separated by thin
plain gaps.

A repeated texture gives ambiguous matches, and a scene needs far more posters than there are
photographs, so no poster repeats another's content at one scale: the k-th use of a
photograph takes the next cell of a grid over it (its four quadrants, then a 3 x 3 grid, then
4 x 4, ...), mirrored on every other grid, and each poster's contrast is stretched to the
full range and tinted by a random colour. Everything is drawn from the texturer's generator,
so a scene is the same for the same seed.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np

#: the scikit-image sample photographs used (``skimage.data`` loaders), colour and grey
PHOTOS = ('astronaut', 'chelsea', 'coffee', 'rocket', 'motorcycle', 'immunohistochemistry',
          'camera', 'coins', 'page', 'text', 'moon', 'brick')
# a poster's height is one to two times the largest shape size the procedural texture of the
# same surface would draw (``WALL_SHAPE_M`` / ``OBJECT_SHAPE_M`` in scenes.py)
POSTER_HEIGHT = (1.0, 2.0)
POSTER_ASPECT = (0.7, 1.6)      # width / height
GAP_FRACTION = 0.04             # the plain gap around a poster, of its height
STRETCH_PERCENTILES = (2.0, 98.0)
MAX_STRETCH_GAIN = 2.5


@functools.lru_cache(maxsize=None)
def load_photo(name: str) -> np.ndarray:
    """Sample photograph ``name`` (one of :data:`PHOTOS`) as (H, W, 3) uint8 RGB, read-only."""
    if name not in PHOTOS:
        raise ValueError(f'unknown photo {name!r}; expected one of {PHOTOS}')
    try:
        from skimage import data
    except ImportError as exc:  # an install requirement; say what is missing
        raise ImportError('the photo scene needs scikit-image (pip install scikit-image)'
                          ) from exc
    img = data.stereo_motorcycle()[0] if name == 'motorcycle' else getattr(data, name)()
    img = np.asarray(img, np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = np.ascontiguousarray(img[..., :3])
    img.flags.writeable = False
    return img


def _grid_cell(use: int) -> tuple[int, int, int]:
    """The ``use``-th cell of the grids 2 x 2, 3 x 3, ...: ``(n, row, col)``."""
    n = 2
    while use >= n * n:
        use -= n * n
        n += 1
    return n, use // n, use % n


class PhotoTexturer:
    """Collage textures for the surfaces of one scene, drawn from ``rng``.

    Call it as the procedural ``_texture`` of scenes.py: ``(w_m, h_m, ppm, min_m, max_m)``
    -> (h, w, 3) uint8 RGB. The photographs are dealt in a shuffled order; the texturer
    counts every photograph's uses across all the surfaces it textures.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.order = [PHOTOS[i] for i in rng.permutation(len(PHOTOS))]
        self.dealt = 0

    def _next_crop(self, aspect: float) -> np.ndarray:
        """The next poster's content: a crop of aspect ``aspect`` (w / h), RGB float 0-1."""
        name = self.order[self.dealt % len(self.order)]
        n, r, c = _grid_cell(self.dealt // len(self.order))
        self.dealt += 1
        img = load_photo(name)
        H, W = img.shape[:2]
        y0, y1 = (r * H) // n, ((r + 1) * H) // n
        x0, x1 = (c * W) // n, ((c + 1) * W) // n
        ch, cw = y1 - y0, x1 - x0
        # the largest crop of the poster's aspect inside the cell, at a random place in it
        h = min(ch, int(cw / aspect))
        w = min(cw, int(round(h * aspect)))
        h, w = max(h, 2), max(w, 2)
        y = y0 + int(self.rng.integers(0, max(1, ch - h + 1)))
        x = x0 + int(self.rng.integers(0, max(1, cw - w + 1)))
        crop = img[y:y + h, x:x + w].astype(np.float32) / 255.0
        if n % 2:  # odd grids mirrored: another view of the same photograph
            crop = crop[:, ::-1]
        lo, hi = np.percentile(crop.mean(axis=2), STRETCH_PERCENTILES)
        # a plain cell (a sky, a dark background) is not stretched into its noise and its
        # JPEG blocks: the gain is bounded
        crop = (crop - lo) / max(hi - lo, 1.0 / MAX_STRETCH_GAIN)
        tint = self.rng.uniform(0.75, 1.0, 3).astype(np.float32)
        return np.clip(crop * tint, 0.0, 1.0)

    def __call__(self, w_m: float, h_m: float, ppm: float, min_m: float,
                 max_m: float) -> np.ndarray:
        """A (h, w, 3) uint8 collage of ``w_m`` x ``h_m`` metres at ``ppm`` texels a metre.

        The size is rounded up to multiples of 4 texels as the procedural textures are (the
        EGL renderer reads RGB rows 4-byte aligned). ``min_m`` is unused: a poster's height is
        :data:`POSTER_HEIGHT` times ``max_m``, what the procedural texture's largest shapes
        would measure.
        """
        del min_m
        w_px, h_px = (max(8, 4 * int(math.ceil(d * ppm / 4.0))) for d in (w_m, h_m))
        rng = self.rng
        img = np.empty((h_px, w_px, 3), np.float32)
        img[:] = rng.uniform(0.1, 0.6)
        y = 0
        while y < h_px:
            row_h = max(8, int(round(max_m * ppm * rng.uniform(*POSTER_HEIGHT))))
            x = 0
            while x < w_px:
                tile_w = max(8, int(round(row_h * rng.uniform(*POSTER_ASPECT))))
                gap = max(1, int(round(GAP_FRACTION * row_h)))
                ph, pw = row_h - 2 * gap, tile_w - 2 * gap
                if ph >= 4 and pw >= 4:
                    crop = self._next_crop(pw / ph)
                    inter = cv2.INTER_AREA if crop.shape[0] > ph else cv2.INTER_LINEAR
                    poster = cv2.resize(crop, (pw, ph), interpolation=inter)
                    ys, xs = y + gap, x + gap
                    vis = img[ys:ys + ph, xs:xs + pw]  # clipped at the texture's edges
                    vis[:] = poster[:vis.shape[0], :vis.shape[1]]
                x += tile_w
            y += row_h
        return np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)
