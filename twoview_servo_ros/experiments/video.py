"""``twoview-servo video BAG OUT``: a short MP4 or GIF of a run from its debug images.

Reads ``two_view/debug_image`` (or ``--topic``) from a rosbag2 directory, as recorded by
``twoview-servo sim --record DIR``, and writes ``OUT``: ``.mp4`` with cv2.VideoWriter (mp4v),
``.gif`` with Pillow. ``--fps`` is the playback rate (default: the recorded rate, from the
header stamps, times ``--speed``); ``--scale`` shrinks the frames (a GIF of full-size frames is
large); ``--every`` keeps every n-th frame.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

import cv2
import numpy as np

from ..cli import types as T
from ..wire.bag import BagError, BagReader
from ..wire.bag import messages as M
from .replay import decode_image, topic_of

DEBUG_IMAGE = '/two_view/debug_image'


def bag_frames(path: str, topic: str = DEBUG_IMAGE, every: int = 1
               ) -> Iterator[tuple[int, np.ndarray]]:
    """(header stamp ns, RGB (H, W, 3) uint8) of the image topic ``topic`` of a bag."""
    with BagReader(path) as r:
        name = topic_of(r, topic)
        if name is None:
            raise BagError(f'bag {path} has no {topic} (topics: {sorted(r.topics)}); record '
                           'with `twoview-servo sim --record DIR`')
        for k, m in enumerate(r.messages(topics=[name])):
            if k % every:
                continue
            img, rgb = decode_image(m.message)
            if img.ndim == 2:
                img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
            elif not rgb:
                img = img[..., ::-1]
            yield M.header_stamp_ns(m.message), np.ascontiguousarray(img)


def write_video(frames: Iterable[np.ndarray], out: str, fps: float) -> int:
    """Write RGB frames (H, W, 3) uint8 of one size to ``out`` (.mp4 or .gif); the count."""
    suffix = Path(out).suffix.lower()
    if suffix not in ('.mp4', '.gif'):
        raise ValueError(f'OUT must end in .mp4 or .gif, got {out!r}')
    if not fps > 0:
        raise ValueError(f'fps must be positive, got {fps}')
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    n = 0
    if suffix == '.gif':
        from PIL import Image
        imgs = [Image.fromarray(f) for f in frames]
        if not imgs:
            raise ValueError('no frames')
        imgs[0].save(out, save_all=True, append_images=imgs[1:],
                     duration=int(round(1000.0 / fps)), loop=0)
        return len(imgs)
    writer: Optional[Any] = None
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                writer = cv2.VideoWriter(out, cv2.VideoWriter_fourcc(*'mp4v'), float(fps),
                                         (w, h))
                if not writer.isOpened():
                    raise ValueError(f'cannot open an MP4 writer for {out}')
            writer.write(np.ascontiguousarray(f[..., ::-1]))
            n += 1
    finally:
        if writer is not None:
            writer.release()
    if n == 0:
        raise ValueError('no frames')
    return n


def video(args: argparse.Namespace) -> int:
    every = max(int(args.every), 1)
    frames = list(bag_frames(args.bag, args.topic, every))
    if not frames:
        raise ValueError(f'bag {args.bag} has no {args.topic} messages')
    fps = args.fps
    if fps is None:
        stamps = np.array([s for s, _ in frames], float) * 1e-9
        dt = np.median(np.diff(stamps)) if len(stamps) > 1 else 0.2
        fps = args.speed / dt if dt > 0 else 5.0
    scale = float(args.scale)

    def scaled() -> Iterator[np.ndarray]:
        for _, f in frames:
            yield f if scale == 1.0 else cv2.resize(f, None, fx=scale, fy=scale,
                                                    interpolation=cv2.INTER_AREA)

    n = write_video(scaled(), args.out, fps)
    print(f'{n} frames of {args.topic} at {fps:.1f} frames/s into {args.out}')
    return 0


def add_parser(sub: Any) -> None:
    p = T.subcommand(sub, 'video', 'MP4 or GIF of a recorded run from its debug images',
                     __doc__)
    p.add_argument('bag', help='rosbag2 directory (from `sim --record DIR`)')
    p.add_argument('out', help='output .mp4 or .gif')
    p.add_argument('--topic', default=DEBUG_IMAGE, help='image topic (Image or CompressedImage)')
    p.add_argument('--fps', type=T.positive_float, default=None, help='playback frames per second')
    p.add_argument('--speed', type=T.positive_float, default=4.0,
                   help='playback speed-up over the recorded rate when --fps is not given')
    p.add_argument('--scale', type=T.positive_float, default=0.5, help='frame scale factor')
    p.add_argument('--every', type=T.positive_int, default=1, help='keep every n-th frame')

    def run(args: argparse.Namespace) -> int:
        try:
            return video(args)
        except (BagError, ValueError, OSError) as exc:
            print(f'twoview-servo video: error: {exc}', file=sys.stderr)
            return 1
    p.set_defaults(func=run)
