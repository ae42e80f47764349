"""``twoview-servo replay BAG``: a recorded run replayed without ROS.

Open loop: the bag's ``camera/image_raw`` frames go through the same core pipeline as the
nodes (``core.pipeline.Pipeline``: matcher -> estimator -> servo loop), with the intrinsics
of the bag's ``camera/camera_info`` and the settings of the params YAML (the node sections
``feature_matcher``, ``model_estimator``, ``switching_controller`` over ``/**``, as the
nodes read them). Writes under ``--out``: ``bag/`` (a rosbag2 directory with the replayed
``cmd_vel``, ``servo/state`` and ``two_view/geometry``, stamped with the source frames'
header stamps), ``replay.png`` (replayed against recorded v, w, e_cx, e_tx, h13, h33) and
``agreement.json``; prints the agreement (max |dv|, |dw| and their RMS over the frames
both runs answered).

The target image: ``--target IMAGE`` (a file, read as the matcher node reads
``target_image_path``), ``--target-from-bag TIME`` (the camera frame nearest to TIME
seconds after the bag's first frame, header stamps), ``--target-stamp SEC`` (the frame
whose header stamp is nearest SEC), or else the bag's ``target/image``.
The servo starts where the recorded one did (the first recorded servo/state not
``idle``), at the first frame when the bag has no servo/state; frames before the start
are answered with zero velocity, as the controller node answers them. When the bag has
servo/state, only the frames the live servo answered are replayed (the live pipeline
keeps only the newest frame, so under load it may skip some).

Time rule (``core.servo.ServoLoop``, the controller node's own step): servo time is the
frame's header stamp, and saturation's dt is the time between consecutive frame stamps,
so a replay reproduces a live run whatever clock the robot ran on.

Recorded commands are read from ``servo/state`` (one per answered frame, keyed by the
frame stamp, v and w as published on cmd_vel); without it, from ``cmd_vel``: the first
command received after each frame (TwistStamped: the one with the frame's stamp).

A missing bag: exit code 2 (bad input). A corrupt or truncated one: a message on stderr, exit
code 1, nothing written (all outputs are staged in a hidden directory / file and moved into
place at the end).

What a bag holds of a run (``read_run``, ``iter_images``, ``topic_of``, ``decode_image``) is
read here for ``plot`` (``experiments.plot_bag``) and ``video`` too; the recording itself,
``sim --record``, is ``experiments.record``'s.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Optional, Sequence

import numpy as np

from ..cli import types as T
from ..wire import layouts
from ..wire.bag import BagError, BagReader, BagWriter, qos_profile_yaml
from ..wire.bag import messages as M
from ..core.camera import PinholeCamera
from ..core.lens import Lens
from ..core.geometry_types import TwoViewGeometry
from ..core.outcome import EXIT_BAD_INPUT, EXIT_RUNTIME
from ..core.p3dx import VelocityLimits
from ..core.params import ParamsError
from ..core.pipeline import Pipeline

log = logging.getLogger('twoview_servo_ros.replay')

IMAGE = '/camera/image_raw'
CAMERA_INFO = '/camera/camera_info'
TARGET = '/target/image'
COMPRESSED = '/compressed'  # image_transport's suffix: IMAGE + COMPRESSED, TARGET + COMPRESSED
CMD_VEL = '/cmd_vel'
STATE = '/servo/state'
GEOMETRY = '/two_view/geometry'
ODOM = '/odom'


class ReplayError(Exception):
    """The bag lacks what a replay or a plot needs."""


class ReplayUsageError(ReplayError):
    """The command line asks for what cannot be done (exit code 2, bad input)."""


# ----------------------------------------------------------------------------------------------
# Images and configuration


def decode_image(msg: Any) -> tuple[np.ndarray, bool]:
    """Decode a bag's sensor_msgs/Image or CompressedImage (JPEG, PNG) -> (uint8 image, rgb
    channel order)."""
    if hasattr(msg, 'format'):  # CompressedImage: format + data
        return M.compressed_msg_to_array(msg)
    return layouts.matcher_input(M.image_msg_to_array(msg), msg.encoding)


def read_image_file(path: str) -> tuple[np.ndarray, bool]:
    import cv2
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ReplayError(f'cannot read target image {path}')
    return img, False  # cv2.imread gives BGR


def load_node_configs(params_path: Optional[str]) -> tuple[dict, VelocityLimits]:
    """Config dataclasses per section as each node would see them, and the limits."""
    from ..core.params import node_configs
    return node_configs(params_path)


def topic_of(reader: BagReader, name: str) -> Optional[str]:
    """Return the bag's topic for ``name`` ('/x' or 'x'), None when absent. For the image
    topics (IMAGE, TARGET) the raw topic, else its ``/compressed`` twin."""
    names = [name] + ([name + COMPRESSED] if name in (IMAGE, TARGET) else [])
    for n in names:
        for t in (n, n.lstrip('/'), '/' + n.lstrip('/')):
            if t in reader.topics:
                return t
    return None


# ----------------------------------------------------------------------------------------------
# Replay


@dataclass
class ReplayedFrame:
    """One answered camera frame: header stamp (ns), geometry, command and servo state."""

    stamp_ns: int
    geometry: TwoViewGeometry
    v: float
    w: float
    state: dict


def replay_frames(frames: Iterable[tuple[int, np.ndarray, bool]],
                  target: tuple[np.ndarray, bool], camera: PinholeCamera, configs: Mapping,
                  limits: VelocityLimits = VelocityLimits(),
                  start_ns: Optional[int] = None,
                  stop_ns: Optional[int] = None, lens: Lens = Lens()) -> Iterator[ReplayedFrame]:
    """Run the node pipeline over ``frames`` (header stamp ns, image, rgb), open loop.

    The servo starts at the first frame stamped >= ``start_ns`` (the first frame if None)
    and is stopped, as by the stop service, from the frame stamped ``stop_ns`` on. ``lens``:
    the recorded camera_info's (the raw pixels are undistorted as the estimator node does).
    """
    pipe = Pipeline(configs, camera, limits, lens=lens)
    pipe.set_target(*target)
    for stamp_ns, image, rgb in frames:
        if stop_ns is not None and stamp_ns >= stop_ns:
            if pipe.started:
                pipe.stop()
        elif not pipe.started and (start_ns is None or stamp_ns >= start_ns):
            pipe.start()
        # the stamp as the header carries it (sec, nanosec), as the nodes read it
        r = pipe.step(image, layouts.stamp_to_sec(*layouts.ns_to_stamp(stamp_ns)), rgb)
        g, v, w, state = r.geometry, r.v, r.w, r.state
        yield ReplayedFrame(stamp_ns, g, v, w, state)


@dataclass
class Recorded:
    """What a bag holds of a run, read in one pass."""

    frames: list = field(default_factory=list)       # (header ns, bag ns) of each image
    camera: Optional[PinholeCamera] = None
    lens: Lens = Lens()
    target_msg: Any = None
    states: list = field(default_factory=list)       # servo-state dicts
    cmds: list = field(default_factory=list)         # (bag ns, header ns or None, v, w)
    geometries: list = field(default_factory=list)   # TwoViewGeometry
    odom: list = field(default_factory=list)         # (header ns, Pose2D paper frame)


def read_run(path: str, need_images: bool) -> Recorded:
    """Read the run topics of a bag; ``BagError`` / ``ReplayError`` when unusable.

    ``need_images``: for a replay (camera frames needed; their pixels are not kept), else
    for a plot (servo/state needed).
    """
    rec = Recorded()
    with BagReader(path) as r:
        names = {k: topic_of(r, k) for k in (IMAGE, CAMERA_INFO, TARGET, CMD_VEL, STATE,
                                             GEOMETRY, ODOM)}
        if need_images and names[IMAGE] is None:
            raise ReplayError(f'bag {path} has no {IMAGE} topic (topics: {sorted(r.topics)})')
        if not need_images and names[STATE] is None:
            raise ReplayError(f'bag {path} has no {STATE} topic to plot '
                              f'(topics: {sorted(r.topics)})')
        wanted = [t for k, t in names.items() if t is not None
                  and (need_images or k not in (IMAGE, TARGET))]
        if not wanted:
            raise ReplayError(f'bag {path} has none of the run topics '
                              f'(topics: {sorted(r.topics)})')
        by = {t: k for k, t in names.items() if t is not None}
        for m in r.messages(topics=wanted):
            kind, msg = by[m.topic], m.message
            try:
                if kind == IMAGE:  # the pixels are read again, frame by frame, when needed
                    rec.frames.append((M.header_stamp_ns(msg), m.stamp_ns))
                elif kind == CAMERA_INFO and rec.camera is None:
                    rec.camera = M.camera_info_to_camera(msg)
                    rec.lens = M.camera_info_to_lens(msg)
                elif kind == TARGET:
                    rec.target_msg = msg
                elif kind == STATE:
                    rec.states.append(M.state_from_msg(msg))
                elif kind == CMD_VEL:
                    st = M.header_stamp_ns(msg) if hasattr(msg, 'header') else None
                    rec.cmds.append((m.stamp_ns, st, *M.twist_from_msg(msg)))
                elif kind == GEOMETRY:
                    rec.geometries.append(M.geometry_from_msg(msg))
                elif kind == ODOM:
                    rec.odom.append((M.header_stamp_ns(msg), M.odometry_from_msg(msg)[0]))
            except ValueError as exc:
                raise ReplayError(f'bag {path}: a {m.topic} message at {m.stamp_ns} ns is '
                                  f'malformed: {exc}') from exc
    return rec


def iter_images(path: str, start_ns: Optional[int] = None, stop_ns: Optional[int] = None
                ) -> Iterator[tuple[int, np.ndarray, bool]]:
    """(header stamp ns, uint8 image, rgb) of the bag's camera frames, in bag order."""
    with BagReader(path) as r:
        topic = topic_of(r, IMAGE)
        for m in r.messages(topics=[topic], start_ns=start_ns, stop_ns=stop_ns):
            try:
                yield (M.header_stamp_ns(m.message), *decode_image(m.message))
            except ValueError as exc:
                raise ReplayError(f'bag {path}: the {topic} frame received at {m.stamp_ns} ns '
                                  f'does not decode: {exc}') from exc


def choose_target(rec: Recorded, args: argparse.Namespace
                  ) -> tuple[tuple[np.ndarray, bool], str]:
    if args.target:
        return read_image_file(args.target), f'file {args.target}'
    stamp = getattr(args, 'target_stamp', None)
    if args.target_from_bag is not None or stamp is not None:
        if not rec.frames:
            raise ReplayError('the bag has no camera frames to take the target from')
        stamps = np.array([f[0] for f in rec.frames], np.int64)
        want = (int(round(float(stamp) * 1e9)) if stamp is not None
                else stamps[0] + int(round(float(args.target_from_bag) * 1e9)))
        i = int(np.argmin(np.abs(stamps - want)))
        hdr, recv = rec.frames[i]
        for h, image, rgb in iter_images(args.bag, recv, recv + 1):
            if h == hdr:
                return (image, rgb), (f'bag frame {i} (stamp {hdr * 1e-9:.9f} s, '
                                      f't = {(hdr - stamps[0]) * 1e-9:.3f} s)')
        raise ReplayError(f'bag frame {i} could not be read again')
    if rec.target_msg is not None:
        return decode_image(rec.target_msg), f'bag topic {TARGET}'
    raise ReplayUsageError(f'no target image: give --target IMAGE or --target-from-bag TIME '
                           f'(the bag has no {TARGET})')


def recorded_start_ns(rec: Recorded) -> Optional[int]:
    """Header stamp of the first frame the recorded servo answered (not idle)."""
    for s in rec.states:
        if s['phase'] != 'idle':
            return int(round(s['stamp'] * 1e9))
    return None


def recorded_stop_ns(rec: Recorded) -> Optional[int]:
    """Header stamp where the recording's trailing run of ``stopped`` states begins.

    A run ends with the stop service (``twoview-servo sim`` calls it), after which the live
    servo answers every frame with zero; the replay stops there too. A trailing no-model
    stop is zero either way, so it needs no distinction.
    """
    stop = None
    for s in rec.states:
        if s['phase'] == 'stopped':
            if stop is None:
                stop = int(round(s['stamp'] * 1e9))
        else:
            stop = None
    return stop


def recorded_commands(rec: Recorded) -> dict[int, dict]:
    """Frame header stamp (ns) -> recorded {v, w, e_cx, ...} (see the module doc)."""
    out: dict[int, dict] = {}
    if rec.states:
        for s in rec.states:
            out[int(round(s['stamp'] * 1e9))] = s
        return out
    if not rec.cmds:
        return out
    stamped = {c[1]: c for c in rec.cmds if c[1] is not None}
    bag_ns = np.array([c[0] for c in rec.cmds], np.int64)
    for k, (hdr, recv) in enumerate(rec.frames):
        if stamped:
            c = stamped.get(hdr)
        else:  # the first command received after the frame, before the next frame
            j = int(np.searchsorted(bag_ns, recv, side='right'))
            nxt = rec.frames[k + 1][1] if k + 1 < len(rec.frames) else None
            c = rec.cmds[j] if j < len(rec.cmds) and (nxt is None or bag_ns[j] <= nxt) \
                else None
        if c is not None:
            out[hdr] = {'stamp': hdr * 1e-9, 'v': c[2], 'w': c[3]}
    return out


def agreement(replayed: Sequence[ReplayedFrame], recorded: Mapping[int, dict]) -> dict:
    """Return max |dv|, |dw| and RMS over the frames both answered, max |d| of the outputs
    and of the end phase's estimates (servo/state v3), and how often one side of each is
    finite where the other is not (not for the estimates of an older bag, which has none)."""
    pairs = [(f, recorded[f.stamp_ns]) for f in replayed if f.stamp_ns in recorded]
    res: dict[str, Any] = {'frames_replayed': len(replayed), 'frames_compared': len(pairs)}
    if not pairs:
        return res
    dv = np.array([f.v - r['v'] for f, r in pairs])
    dw = np.array([f.w - r['w'] for f, r in pairs])
    res.update(max_abs_dv=float(np.max(np.abs(dv))), max_abs_dw=float(np.max(np.abs(dw))),
               rms_dv=float(np.sqrt(np.mean(dv ** 2))), rms_dw=float(np.sqrt(np.mean(dw ** 2))))
    for k in ('e_cx', 'e_tx', 'h13', 'h33', 'd_over_nz_est', 'alpha_x_est'):
        a = np.array([f.state.get(k, math.nan) for f, _ in pairs], float)
        b = np.array([r.get(k, math.nan) for _, r in pairs], float)
        both = np.isfinite(a) & np.isfinite(b)
        res[f'max_abs_d{k}'] = float(np.max(np.abs(a[both] - b[both]))) if both.any() else None
        if k.endswith('_est') and not np.isfinite(b).any():
            continue  # a bag of servo/state v2 or older: no estimates to compare with
        res[f'{k}_finite_mismatch'] = int(np.sum(np.isfinite(a) != np.isfinite(b)))
    return res


def write_replay_bag(path: Path, frames: Sequence[ReplayedFrame]) -> None:
    with BagWriter(path) as w:
        q = qos_profile_yaml()
        w.add_topic(CMD_VEL, M.TWIST, q)
        w.add_topic(STATE, M.FLOAT64_MULTI_ARRAY, q)
        w.add_topic(GEOMETRY, M.FLOAT64_MULTI_ARRAY, q)
        for f in frames:
            w.write(GEOMETRY, f.stamp_ns, M.geometry_to_msg(f.geometry))
            w.write(CMD_VEL, f.stamp_ns, M.twist_to_msg(f.v, f.w))
            w.write(STATE, f.stamp_ns, M.state_to_msg(f.state))


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_replay(frames: Sequence[ReplayedFrame], recorded: Mapping[int, dict], path: str,
                title: str = '') -> None:
    """Replayed against recorded v, w, e_cx, e_tx, h13, h33 over the frame time."""
    plt = _plt()
    t0 = min([f.stamp_ns for f in frames] + list(recorded)) if (frames or recorded) else 0
    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    rec = sorted(recorded.items())
    for a, (k, unit) in zip(ax.flat, (('v', 'm/s'), ('w', 'rad/s'), ('e_cx', 'px'),
                                      ('e_tx', 'px'), ('h13', 'px'), ('h33', ''))):
        a.plot([(s - t0) * 1e-9 for s, _ in rec], [r.get(k, math.nan) for _, r in rec],
               'k-', lw=2.5, alpha=0.35, label='recorded')
        a.plot([(f.stamp_ns - t0) * 1e-9 for f in frames],
               [f.state.get(k, math.nan) if k not in ('v', 'w') else getattr(f, k)
                for f in frames], 'r-', lw=1, label='replayed')
        a.set_ylabel(f'{k} ({unit})' if unit else k)
    for a in ax[-1]:
        a.set_xlabel('t (s, frame stamps)')
    ax.flat[0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _staging_dir(out: Path) -> Path:
    if out.exists():
        raise ReplayUsageError(f'{out} exists already; choose another --out')
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f'.{out.name}.partial-', dir=out.parent))


def replay(args: argparse.Namespace) -> int:
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.parent / f'{bag.name}_replay'
    if out.exists():
        raise ReplayUsageError(f'{out} exists already; choose another --out')
    configs, limits = load_node_configs(args.params)
    rec = read_run(str(bag), need_images=True)
    if rec.camera is None:
        raise ReplayError(f'bag {bag} has no {CAMERA_INFO}: the intrinsics are unknown')
    if not rec.frames:
        raise ReplayError(f'bag {bag} has no camera frames')
    target, target_src = choose_target(rec, args)
    start_ns = recorded_start_ns(rec)
    stop_ns = recorded_stop_ns(rec)
    images = iter_images(str(bag))
    answered = {int(round(st['stamp'] * 1e9)) for st in rec.states}
    if answered:
        # the servo sees only the frames the live one answered: a frame the live pipeline
        # dropped (newest-only queues under load) changes dt and so the saturated command
        images = (f for f in images if f[0] in answered)
    try:
        frames = list(replay_frames(images, target, rec.camera, configs, limits, start_ns,
                                    stop_ns, rec.lens))
    except ValueError as exc:  # an undecodable image, a target without features
        raise ReplayError(str(exc)) from exc
    recorded = recorded_commands(rec)
    agree = agreement(frames, recorded)
    agree.update(bag=str(bag), target=target_src,
                 servo_start_s=None if start_ns is None else start_ns * 1e-9)
    staging = _staging_dir(out)
    try:
        write_replay_bag(staging / 'bag', frames)
        plot_replay(frames, recorded, str(staging / 'replay.png'), f'replay of {bag.name}')
        (staging / 'agreement.json').write_text(json.dumps(agree, indent=1))
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    print(f'replayed {len(frames)} frames of {bag} (target: {target_src}) into {out}')
    if 'max_abs_dv' in agree:
        print(f"agreement over {agree['frames_compared']} frames: max |dv| "
              f"{agree['max_abs_dv']:.3g} m/s, max |dw| {agree['max_abs_dw']:.3g} rad/s, "
              f"RMS dv {agree['rms_dv']:.3g} m/s, RMS dw {agree['rms_dw']:.3g} rad/s")
    else:
        print('no recorded servo/state or cmd_vel to compare with')
    tol = args.tolerance
    if tol is not None and 'max_abs_dv' in agree and \
            max(agree['max_abs_dv'], agree['max_abs_dw']) > tol:
        log.error(f'disagreement above --tolerance {tol:g}')
        return 3
    return 0


# ----------------------------------------------------------------------------------------------
# CLI


def guarded(fn):
    """``fn`` as a subcommand: a bad params file, bag or request is an exit code and a line on
    stderr, not a traceback (replay and plot alike)."""
    def run(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except ParamsError as exc:  # a bad params file is bad input, as in every subcommand
            print(f"twoview-servo {getattr(args, 'cmd', fn.__name__)}: error: {exc}",
                  file=sys.stderr)
            return EXIT_BAD_INPUT
        except (BagError, ReplayError, ValueError, OSError) as exc:
            log.error(f"twoview-servo {getattr(args, 'cmd', fn.__name__)}: error: {exc}")
            return EXIT_BAD_INPUT if isinstance(exc, ReplayUsageError) else EXIT_RUNTIME
    return run


def add_parser(sub: Any) -> None:
    p = T.subcommand(sub, 'replay', 'run the pipeline open loop over a recorded bag and '
                     'compare with the recorded commands', __doc__)
    p.add_argument('bag', type=T.existing_path, help='rosbag2 directory (MCAP or sqlite3)')
    g = p.add_mutually_exclusive_group()
    g.add_argument('--target', metavar='IMAGE', help='target image file')
    g.add_argument('--target-from-bag', metavar='TIME', type=T.non_negative_float,
                   help='take the target from the bag frame nearest TIME s after its first')
    g.add_argument('--target-stamp', metavar='SEC', type=T.non_negative_float,
                   help='take the target from the bag frame with the header stamp nearest '
                   'SEC (as `sim` logs "target from image stamp SEC")')
    p.add_argument('--params', type=T.existing_path,
                   help='ROS 2 params YAML (default: the package config)')
    p.add_argument('--out', metavar='DIR', help='output directory (default: BAG_replay)')
    p.add_argument('--tolerance', type=T.non_negative_float, default=None,
                   help='exit 3 when max |dv| or |dw| exceeds this')
    p.set_defaults(func=guarded(replay))
