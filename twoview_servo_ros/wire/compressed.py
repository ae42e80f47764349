"""sensor_msgs/CompressedImage payloads (image_transport's ``compressed``): JPEG and PNG.

The layout of the message is two fields, ``format`` and ``data``. ``format`` is ``jpeg`` or
``png``, or compressed_image_transport's long form (``"rgb8; jpeg compressed bgr8"``); the
data are the file bytes, which say what they are by their signature, so a payload whose
signature contradicts ``format`` is rejected. Decoding is cv2.imdecode (BGR, or grey for a
grey image); the pixel count is bounded like a raw image's. No rclpy here: the nodes and the
bag tools share these functions.
"""
from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from .layouts import DEFAULT_MAX_PIXELS

SIGNATURES = {'jpeg': b'\xff\xd8\xff', 'png': b'\x89PNG\r\n\x1a\n'}


def format_kind(fmt: str) -> str:
    """``jpeg``, ``png`` or '' (not stated) from a CompressedImage ``format``."""
    f = (fmt or '').lower()
    if 'jpeg' in f or 'jpg' in f:
        return 'jpeg'
    if 'png' in f:
        return 'png'
    if f.strip():
        raise ValueError(f'unsupported CompressedImage format {fmt!r} (jpeg or png)')
    return ''


def decode(fmt: str, data: Any, max_pixels: int = DEFAULT_MAX_PIXELS
           ) -> tuple[np.ndarray, bool]:
    """CompressedImage (format, data) -> ((H, W) or (H, W, 3) uint8, is_rgb = False).

    Raises ``ValueError`` with the reason: empty data, an unsupported format, a signature
    that is neither JPEG nor PNG or not the stated one, data that does not decode, or more
    than ``max_pixels`` pixels.
    """
    buf = np.frombuffer(memoryview(data).cast('B'), np.uint8) if not isinstance(
        data, np.ndarray) else np.asarray(data, np.uint8).reshape(-1)
    if buf.size == 0:
        raise ValueError('compressed image has no data')
    stated = format_kind(fmt)
    head = buf[:8].tobytes()
    actual = next((k for k, sig in SIGNATURES.items() if head.startswith(sig)), '')
    if not actual:
        raise ValueError(f'compressed image data is neither JPEG nor PNG (first bytes '
                         f'{head.hex()}, format {fmt!r})')
    if stated and stated != actual:
        raise ValueError(f'compressed image format says {stated} but the data are {actual}')
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise ValueError(f'{actual} data of {buf.size} bytes do not decode (truncated or '
                         'corrupt)')
    if img.shape[0] * img.shape[1] > max_pixels:
        raise ValueError(f'compressed image {img.shape[1]}x{img.shape[0]} exceeds the limit '
                         f'of {max_pixels} pixels')
    if img.dtype != np.uint8:
        img = (img.astype(np.float64) / 257.0).round().astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    return np.ascontiguousarray(img), False


def encode(image: np.ndarray, rgb: bool, kind: str = 'jpeg', quality: int = 90
           ) -> tuple[str, bytes]:
    """(H, W[, 3]) uint8 -> (format, data) of a CompressedImage (``kind`` jpeg or png).

    ``format`` is compressed_image_transport's form, e.g. ``"rgb8; jpeg compressed bgr8"``.
    """
    if kind not in SIGNATURES:
        raise ValueError(f'kind must be jpeg or png, got {kind!r}')
    a = np.asarray(image, np.uint8)
    colour = a.ndim == 3
    bgr = a[..., ::-1] if colour and rgb else a
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if kind == 'jpeg' else []
    ok, buf = cv2.imencode('.jpg' if kind == 'jpeg' else '.png', np.ascontiguousarray(bgr),
                           params)
    if not ok:
        raise ValueError(f'{kind} encoding failed')
    src = ('rgb8' if rgb else 'bgr8') if colour else 'mono8'
    return f'{src}; {kind} compressed {"bgr8" if colour else "mono8"}', buf.tobytes()
