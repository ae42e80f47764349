"""CompressedImage input: the codec, the matcher's ``image_transport: compressed``, and bags.

- the codec (``compressed_image``): PNG is lossless, JPEG close; bad data get a clear error;
- the matcher node on ``camera/image_raw/compressed``: JPEG frames give matches, bad data are
  rejected and counted and give nothing (as a bad raw image: the watchdog stops the robot);
  a taught target is republished on the latched ``target/image`` (what a recording needs);
- ``twoview-servo replay`` of compressed twins of test_replay's raw bag, with no target
  argument (the bag's ``target/image/compressed``): PNG reproduces the raw bag's commands
  within 1e-6; JPEG at quality 95 within the tolerances stated below.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from test_nodes_inprocess import plane_pair, spin_until
from test_replay import N_FRAMES, read_topic, run  # noqa: F401 - run is a fixture
from twoview_servo_ros import cli
from twoview_servo_ros.wire import compressed as compressed_image
from twoview_servo_ros.wire.bag import BagReader, BagWriter
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.nodes import conversions as conv
from twoview_servo_ros.nodes.common import latest_only_qos, transient_local_qos
from twoview_servo_ros.nodes.matcher_node import MatcherNode
from twoview_servo_ros.experiments import replay as R

DOMAIN_ID = 227
# JPEG quality 95 against the raw twin: JPEG moves features by fractions of a pixel, so the
# commands differ (measured max 0.015 m/s and 0.026 rad/s over the 18 frames, at |v| up to
# about 0.2 m/s); about twice that is the stated tolerance
JPEG_TOL_V = 0.03   # m/s
JPEG_TOL_W = 0.05   # rad/s


def test_codec_round_trips_and_errors():
    tgt, _ = plane_pair()
    fmt, png = compressed_image.encode(tgt, True, 'png')
    assert 'png' in fmt
    img, rgb = compressed_image.decode(fmt, png)
    assert not rgb and np.array_equal(img[..., ::-1], tgt)  # decoded BGR, lossless
    fmt, jpg = compressed_image.encode(tgt, True, 'jpeg', 95)
    img, _ = compressed_image.decode('jpeg', jpg)
    assert np.abs(img[..., ::-1].astype(int) - tgt).mean() < 8.0  # chroma subsampled
    grey, _ = compressed_image.decode('png', compressed_image.encode(tgt[..., 0], False,
                                                                     'png')[1])
    assert grey.shape == (480, 640)
    with pytest.raises(ValueError, match='no data'):
        compressed_image.decode('jpeg', b'')
    with pytest.raises(ValueError, match='neither JPEG nor PNG'):
        compressed_image.decode('jpeg', b'not an image at all')
    with pytest.raises(ValueError, match='do not decode'):
        compressed_image.decode('jpeg', jpg[:40])
    with pytest.raises(ValueError, match='says png but the data are jpeg'):
        compressed_image.decode('png', jpg)
    with pytest.raises(ValueError, match='unsupported CompressedImage format'):
        compressed_image.decode('tiff', jpg)


@pytest.fixture
def ctx(ros_context):
    return ros_context(DOMAIN_ID)


@pytest.mark.ros
def test_matcher_compressed_transport(ctx, tmp_path):
    tgt, cur = plane_pair()
    path = tmp_path / 'target.png'
    cv2.imwrite(str(path), tgt[..., ::-1])
    matcher = MatcherNode(context=ctx, parameter_overrides=[
        Parameter('image_transport', value='compressed'),
        Parameter('target_image_path', value=str(path))])
    probe = rclpy.create_node('probe', context=ctx)
    got, targets = [], []
    from sensor_msgs.msg import PointCloud2
    probe.create_subscription(PointCloud2, 'two_view/matches', got.append, 10)
    probe.create_subscription(Image, 'target/image', targets.append, transient_local_qos())
    pub = probe.create_publisher(CompressedImage, 'camera/image_raw/compressed',
                                 latest_only_qos())
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(matcher)
    ex.add_node(probe)
    try:
        # the taught target (from the file) is republished, latched, at its size
        assert spin_until(ex, lambda: bool(targets), 5.0)
        assert (targets[-1].width, targets[-1].height, targets[-1].encoding) == (
            640, 480, 'bgr8')
        bad = CompressedImage(format='jpeg')
        bad.data = b'\xff\xd8\xff\xe0 truncated'
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not matcher.diag.counters.get('rejected_images'):
            pub.publish(bad)
            spin_until(ex, lambda: False, 0.2)
        assert matcher.diag.counters.get('rejected_images', 0) >= 1
        assert not got  # a bad frame produces nothing
        good = conv.array_to_compressed_msg(cur, True, Header(frame_id='cam'), 'jpeg', 90)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not got:
            pub.publish(good)
            spin_until(ex, lambda: bool(got), 0.3)
        assert got and got[-1].width >= 30
        assert matcher.diag.counters.get('images') >= 1
    finally:
        for n in (matcher, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown()


def compressed_twin(src: Path, dst: Path, kind: str, quality: int = 95) -> None:
    """The bag at ``src`` with its camera frames as CompressedImage (``kind``) on
    ``/camera/image_raw/compressed`` and its first frame as ``/target/image/compressed``."""
    with BagReader(src) as r, BagWriter(dst) as w:
        for t, info in r.topics.items():
            if t == R.IMAGE:
                w.add_topic(R.IMAGE + R.COMPRESSED, M.COMPRESSED_IMAGE, info.qos_profiles_yaml)
                w.add_topic(R.TARGET + R.COMPRESSED, M.COMPRESSED_IMAGE,
                            info.qos_profiles_yaml)
            else:
                w.add_topic(t, info.msgtype, info.qos_profiles_yaml)
        first = True
        for m in r.messages():
            if m.topic != R.IMAGE:
                w.write(m.topic, m.stamp_ns, m.message)
                continue
            img, rgb = R.decode_image(m.message)
            ns = M.header_stamp_ns(m.message)
            msg = M.array_to_compressed_msg(img, rgb, M.header(ns, 'camera'), kind, quality)
            w.write(R.IMAGE + R.COMPRESSED, m.stamp_ns, msg)
            if first:  # frame 0 was taken at the target pose (test_replay's recording)
                w.write(R.TARGET + R.COMPRESSED, m.stamp_ns, msg)
                first = False


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize('kind', ['png', 'jpeg'])
def test_compressed_bag_replays_like_its_raw_twin(run, tmp_path, capsys, kind):  # noqa: F811
    d, params, states = run
    bag = tmp_path / f'{kind}_bag'
    compressed_twin(d / 'run', bag, kind)
    out = tmp_path / 'out'
    rc = cli.main(['replay', str(bag), '--params', str(params), '--out', str(out),
                   '--tolerance', '1'])
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert 'target/image' in text.out
    agree = json.loads((out / 'agreement.json').read_text())
    assert agree['frames_compared'] == N_FRAMES
    cmds = np.array([M.twist_from_msg(m) for m in read_topic(out / 'bag', '/cmd_vel')])
    rec = np.array([(s['v'], s['w']) for s in states])
    dv, dw = np.abs(cmds - rec).max(axis=0)
    if kind == 'png':
        assert dv < 1e-6 and dw < 1e-6
    else:
        assert dv < JPEG_TOL_V and dw < JPEG_TOL_W, f'JPEG twin: max |dv| {dv}, |dw| {dw}'
        print(f'JPEG q95 twin: max |dv| {dv:.2e} m/s, |dw| {dw:.2e} rad/s')
