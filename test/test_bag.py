"""rosbag2 writing and reading: round trips in MCAP and sqlite3, splitting, corruption."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ruamel.yaml import YAML

from twoview_servo_ros.wire import layouts
from twoview_servo_ros.wire.bag import BagError, BagReader, BagWriter, qos_profile_yaml, typestore
from twoview_servo_ros.wire.bag import messages as M
from twoview_servo_ros.core.camera import PinholeCamera
from twoview_servo_ros.core.geometry_types import TwoViewGeometry

STORAGES = ['mcap', 'sqlite3']
T0 = 1_700_000_000_000_000_000
RNG = np.random.default_rng(7)
RGB = RNG.integers(0, 256, (6, 7, 3), dtype=np.uint8)
MONO = RNG.integers(0, 256, (6, 7), dtype=np.uint8)
CAM = PinholeCamera(500.0, 505.0, 3.5, 3.0, 7, 6)
CUR = RNG.uniform(0, 300, (9, 2)).astype(np.float32)
TGT = RNG.uniform(0, 300, (9, 2)).astype(np.float32)
SCORE = RNG.uniform(0, 0.8, 9).astype(np.float32)
H_ = np.eye(3)
H_[0, 2] = 4.0
GEOM = TwoViewGeometry(stamp=T0 * 1e-9, n_matches=9, F=np.ones((3, 3)) / 3, H=H_, e_cx=-5.0,
                       e_tx=6.0, f_inliers=8, h_inliers=7, f_residual_px=0.2,
                       h_residual_px=0.3, f_valid=True, h_valid=True, reason='ok')
GEOM_BAD = TwoViewGeometry(stamp=T0 * 1e-9, n_matches=3, reason='too few matches')
STATE = {'stamp': 1.0, 't_servo': 0.5, 'phase': 'pre', 'delta': 1, 'v': 0.1, 'w': 0.2,
         'e_cx': -1.0, 'd_over_nz_est': -8.5}


def padded_image() -> object:
    """An rgb8 Image whose rows carry 3 bytes of padding (step 24 for width 7)."""
    step = 7 * 3 + 3
    buf = np.full((6, step), 0xEE, np.uint8)
    buf[:, :21] = RGB.reshape(6, 21)
    return typestore().types['sensor_msgs/msg/Image'](
        header=M.header(T0, 'cam'), height=6, width=7, encoding='rgb8', is_bigendian=0,
        step=step, data=buf.reshape(-1))


TOPICS = {
    '/camera/image_raw': ('sensor_msgs/msg/Image', lambda: M.array_to_image_msg(
        RGB, 'rgb8', M.header(T0, 'cam'))),
    '/bgr': ('sensor_msgs/msg/Image',
             lambda: M.array_to_image_msg(RGB[:, :, ::-1], 'bgr8', M.header(T0))),
    '/mono': ('sensor_msgs/msg/Image', lambda: M.array_to_image_msg(MONO, 'mono8', M.header(T0))),
    '/padded': ('sensor_msgs/msg/Image', padded_image),
    '/camera/camera_info': ('sensor_msgs/msg/CameraInfo',
                            lambda: M.camera_to_camera_info(CAM, M.header(T0, 'cam'))),
    '/cmd_vel': ('geometry_msgs/msg/Twist', lambda: M.twist_to_msg(0.25, -0.5)),
    '/cmd_vel_stamped': ('geometry_msgs/msg/TwistStamped',
                         lambda: M.twist_to_msg(0.25, -0.5, True, M.header(T0, 'base_link'))),
    '/two_view/matches': ('sensor_msgs/msg/PointCloud2',
                          lambda: M.matches_to_msg(M.header(T0, 'cam'), CUR, TGT, SCORE)),
    '/two_view/geometry': ('std_msgs/msg/Float64MultiArray', lambda: M.geometry_to_msg(GEOM)),
    '/two_view/geometry_invalid': ('std_msgs/msg/Float64MultiArray',
                                   lambda: M.geometry_to_msg(GEOM_BAD)),
    '/servo/state': ('std_msgs/msg/Float64MultiArray', lambda: M.state_to_msg(STATE)),
}


def write_all(path: Path, storage: str, repeat: int = 2, topics: tuple[str, ...] = ()) -> None:
    """A bag with ``repeat`` messages of each of ``topics`` (default all of TOPICS)."""
    chosen = {k: v for k, v in TOPICS.items() if not topics or k in topics}
    with BagWriter(path, storage) as w:
        for topic, (msgtype, _) in chosen.items():
            w.add_topic(topic, msgtype, qos_profile_yaml(transient_local=topic == '/padded'))
        for i in range(repeat):
            for k, (topic, (_, make)) in enumerate(chosen.items()):
                w.write(topic, T0 + i * 1_000_000 + k, make())


def check_message(topic: str, msg: object) -> None:
    if topic in ('/camera/image_raw', '/padded'):
        assert np.array_equal(M.image_msg_to_array(msg), RGB)
    elif topic == '/bgr':
        assert np.array_equal(M.image_msg_to_array(msg)[:, :, ::-1], RGB)
    elif topic == '/mono':
        assert np.array_equal(M.image_msg_to_array(msg), MONO)
    elif topic == '/camera/camera_info':
        assert M.camera_info_to_camera(msg) == CAM
    elif topic.startswith('/cmd_vel'):
        assert M.twist_from_msg(msg) == (0.25, -0.5)
    elif topic == '/two_view/matches':
        c, t, s = M.matches_from_msg(msg)
        assert np.array_equal(c, CUR) and np.array_equal(t, TGT) and np.array_equal(s, SCORE)
    elif topic.startswith('/two_view/geometry'):
        g, ref = M.geometry_from_msg(msg), GEOM if topic.endswith('geometry') else GEOM_BAD
        assert g.reason == ref.reason and g.f_valid == ref.f_valid
        assert np.array_equal(g.F, ref.F, equal_nan=True)
        assert np.array_equal(g.H, ref.H, equal_nan=True)
    elif topic == '/servo/state':
        s = M.state_from_msg(msg)
        assert s['phase'] == 'pre' and s['e_cx'] == -1.0 and s['w'] == 0.2
        assert s['d_over_nz_est'] == -8.5 and np.isnan(s['alpha_x_est'])  # not estimated
    else:
        raise AssertionError(topic)
    if hasattr(msg, 'header'):
        assert M.header_stamp_ns(msg) == T0


@pytest.mark.parametrize('storage', STORAGES)
def test_round_trip(tmp_path: Path, storage: str) -> None:
    path = tmp_path / 'bag'
    write_all(path, storage)
    suffix = '.mcap' if storage == 'mcap' else '.db3'
    assert sorted(os.listdir(path)) == ['bag_0' + suffix, 'metadata.yaml']
    assert os.listdir(tmp_path) == ['bag']  # no staging directory left behind
    with BagReader(path) as r:
        assert r.storage == storage and r.files == ['bag_0' + suffix]
        assert r.message_count == 2 * len(TOPICS)
        assert r.start_ns == T0 and r.duration_ns == 1_000_000 + len(TOPICS) - 1
        assert {k: v.msgtype for k, v in r.topics.items()} == \
            {k: v[0] for k, v in TOPICS.items()}
        assert all(v.count == 2 for v in r.topics.values())
        assert 'transient_local' in r.topics['/padded'].qos_profiles_yaml
        assert r.topics['/mono'].qos_profiles_yaml == qos_profile_yaml()
        seen = []
        for m in r:
            check_message(m.topic, m.message)
            assert m.msgtype == TOPICS[m.topic][0]
            seen.append((m.stamp_ns, m.topic))
        assert seen == sorted(seen) and len(seen) == 2 * len(TOPICS)
        few = list(r.messages(['/mono', '/cmd_vel'], start_ns=T0 + 1))
        assert [m.topic for m in few] == ['/mono', '/cmd_vel', '/mono', '/cmd_vel']
        assert [m.stamp_ns for m in r.messages(stop_ns=T0 + 1)] == [T0]
        raw = next(r.messages(['/cmd_vel'], raw=True))
        assert isinstance(raw.message, bytes)
        assert typestore().deserialize_cdr(raw.message, raw.msgtype).linear.x == 0.25
        with pytest.raises(BagError, match=r"no topics \['/nope'\]"):
            list(r.messages(['/nope']))
    meta = YAML(typ='safe').load((path / 'metadata.yaml').read_text())
    meta = meta['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == storage
    assert meta['relative_file_paths'] == ['bag_0' + suffix]


def test_split_by_size_and_duration(tmp_path: Path) -> None:
    img = M.array_to_image_msg(np.zeros((10, 10, 3), np.uint8), 'rgb8')
    size = len(typestore().serialize_cdr(img, 'sensor_msgs/msg/Image'))
    # files: [0 1] [2 3] [4 tw] [5 6] [7 8] [9]; [0 1 2] [3 4 tw] [5 6 7] [8 9];
    # by 0.25 s: [0 1 2] [3 4 tw 5] [6 7 8] [9]
    cases = [('mcap', {'max_bytes': 2 * size}, 6), ('sqlite3', {'max_bytes': 3 * size}, 4),
             ('mcap', {'max_duration_s': 0.25}, 4)]
    for storage, kw, n_files in cases:
        path = tmp_path / f'split_{storage}_{len(os.listdir(tmp_path))}'
        with BagWriter(path, storage, **kw) as w:
            w.add_topic('/img', 'sensor_msgs/Image')
            for i in range(10):
                if i == 5:  # a topic that appears mid-recording
                    w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
                    w.write('/cmd_vel', T0 + i * 100_000_000, M.twist_to_msg(1.0, 0.0))
                w.write('/img', T0 + i * 100_000_000, img)
            assert w.n_files == n_files
        meta = YAML(typ='safe').load((path / 'metadata.yaml').read_text())
        info = meta['rosbag2_bagfile_information']
        files = [f'{path.name}_{i}{".mcap" if storage == "mcap" else ".db3"}'
                 for i in range(n_files)]
        assert info['relative_file_paths'] == files == [f['path'] for f in info['files']]
        assert sum(f['message_count'] for f in info['files']) == info['message_count'] == 11
        assert sorted(os.listdir(path)) == sorted(files + ['metadata.yaml'])
        with BagReader(path) as r:
            assert r.files == files and r.message_count == 11
            assert r.topics['/img'].count == 10 and r.topics['/cmd_vel'].count == 1
            stamps = [m.stamp_ns for m in r.messages(['/img'])]
            assert stamps == [T0 + i * 100_000_000 for i in range(10)]
            assert r.duration_ns == 900_000_000


def test_mcap_is_readable_by_the_mcap_library(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / 'bag'
    write_all(path, 'mcap', repeat=1)
    with open(path / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(TOPICS)
        got = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert 'offered_qos_profiles' in channel.metadata
            got[channel.topic] = (schema.name, decoded, message.log_time)
    assert set(got) == set(TOPICS)
    name, img, stamp = got['/camera/image_raw']
    assert name == 'sensor_msgs/msg/Image' and stamp == T0
    assert (img.height, img.width, img.encoding, img.step) == (6, 7, 'rgb8', 21)
    assert np.array_equal(np.frombuffer(bytes(img.data), np.uint8).reshape(6, 7, 3), RGB)
    _, pad, _ = got['/padded']
    assert pad.step == 24 and len(pad.data) == 6 * 24
    _, info, _ = got['/camera/camera_info']
    assert list(info.k) == CAM.K.reshape(9).tolist()
    _, geo, _ = got['/two_view/geometry']
    g = layouts.geometry_from_array(
        geo.data, layouts.reason_from_labels([d.label for d in geo.layout.dim]))
    assert g.reason == 'ok' and g.e_cx == -5.0 and g.h13 == 4.0
    _, cloud, _ = got['/two_view/matches']
    c, t, s = layouts.matches_from_cloud(cloud.fields, cloud.point_step, cloud.width,
                                         cloud.height, bytes(cloud.data), cloud.is_bigendian)
    assert np.array_equal(c, CUR) and np.array_equal(s, SCORE)
    _, tw, _ = got['/cmd_vel_stamped']
    assert tw.twist.linear.x == 0.25 and tw.header.frame_id == 'base_link'


@pytest.mark.parametrize('storage', STORAGES)
def test_servo_state_of_older_layouts_reads_from_a_bag(tmp_path: Path, storage: str) -> None:
    """A bag recorded with servo/state v1 or v2 (16 or 17 values): the fields they carry,
    the end phase's estimates NaN."""
    path = tmp_path / 'old'
    with BagWriter(path, storage) as w:
        w.add_topic('/servo/state', 'std_msgs/msg/Float64MultiArray')
        for i, n in enumerate((16, 17)):
            msg = M.state_to_msg(dict(STATE, end_reason='converged'))
            msg.data = np.array(msg.data[:n], float)
            msg.data[0] = 1 if n == 16 else 2
            msg.layout.dim = msg.layout.dim[:n]
            w.write('/servo/state', T0 + i, msg)
    with BagReader(path) as r:
        got = [M.state_from_msg(m.message) for m in r]
    assert [s['end_reason'] for s in got] == ['', 'converged']
    for s in got:
        assert s['phase'] == 'pre' and s['e_cx'] == -1.0 and s['w'] == 0.2
        assert np.isnan(s['d_over_nz_est']) and np.isnan(s['alpha_x_est'])


def test_writer_leaves_nothing_on_error(tmp_path: Path) -> None:
    path = tmp_path / 'bag'
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriter(path, 'mcap', max_bytes=100) as w:
            w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
            for i in range(5):
                w.write('/cmd_vel', T0 + i, M.twist_to_msg(0.1, 0.0))
            raise RuntimeError('boom')
    assert os.listdir(tmp_path) == []
    w = BagWriter(path, 'sqlite3')
    w.open()
    w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
    w.abort()
    assert os.listdir(tmp_path) == []


def test_writer_rejections(tmp_path: Path) -> None:
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists').open()
    with pytest.raises(ValueError, match='storage must be one of'):
        BagWriter(tmp_path / 'x', 'rosbag1')
    with pytest.raises(ValueError, match='max_bytes'):
        BagWriter(tmp_path / 'x', max_bytes=0)
    with pytest.raises(ValueError, match='max_duration_s'):
        BagWriter(tmp_path / 'x', max_duration_s=float('inf'))
    with pytest.raises(BagError, match='not open'):
        BagWriter(tmp_path / 'x').write('/a', 0, b'')
    with BagWriter(tmp_path / 'ok') as w:
        w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
        with pytest.raises(ValueError, match='already added'):
            w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist')
        with pytest.raises(ValueError, match='unknown message type'):
            w.add_topic('/x', 'my_msgs/msg/Nope')
        with pytest.raises(ValueError, match='pkg/msg/Type'):
            w.add_topic('/x', 'Twist')
        with pytest.raises(ValueError, match='QoS profile list'):
            w.add_topic('/x', 'geometry_msgs/msg/Twist', '- {depth: 1}')
        with pytest.raises(ValueError, match=r"not added; added: \['/cmd_vel'\]"):
            w.write('/y', 0, M.twist_to_msg(0, 0))
        with pytest.raises(ValueError, match='carries geometry_msgs/msg/Twist'):
            w.write('/cmd_vel', 0, M.state_to_msg(STATE))
        with pytest.raises(ValueError, match='stamp_ns'):
            w.write('/cmd_vel', -1, M.twist_to_msg(0, 0))
        cdr = bytes(typestore().serialize_cdr(M.twist_to_msg(1.5, 0.5),
                                              'geometry_msgs/msg/Twist'))
        w.write('/cmd_vel', 5, cdr)
    with BagReader(tmp_path / 'ok') as r:
        assert [M.twist_from_msg(m.message) for m in r] == [(1.5, 0.5)]


def test_custom_type_is_decoded_from_the_embedded_definition(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('std_msgs/Header header\nfloat64[] values\nstring note',
                                      'my_msgs/msg/Probe'))
    probe = store.types['my_msgs/msg/Probe'](header=M.header(T0, 'x'),
                                             values=np.array([1.0, 2.5]), note='hi')
    with Writer(tmp_path / 'custom', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/probe', 'my_msgs/msg/Probe', typestore=store)
        w.write(conn, T0, store.serialize_cdr(probe, 'my_msgs/msg/Probe'))
    assert 'my_msgs/msg/Probe' not in typestore().types
    with BagReader(tmp_path / 'custom') as r:
        (m,) = list(r)
    assert m.msgtype == 'my_msgs/msg/Probe' and m.message.note == 'hi'
    assert m.message.values.tolist() == [1.0, 2.5] and m.message.header.frame_id == 'x'


# -- missing, truncated and corrupt bags ------------------------------------------------------


# Fewer topics than the round trip: opening parses each topic's QoS YAML, the bulk of the cost.
SMALL = ('/padded', '/two_view/matches', '/two_view/geometry', '/camera/camera_info')


@pytest.fixture(scope='module')
def good_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('good')
    out = {}
    for storage in STORAGES:
        out[storage] = root / storage
        write_all(out[storage], storage, repeat=2, topics=SMALL)
    return out


def read_everything(path: Path) -> int:
    with BagReader(path) as r:
        _ = r.topics, r.duration_ns
        return sum(1 for _ in r)


def storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))


def test_missing_bags(tmp_path: Path, good_bags: dict[str, Path]) -> None:
    with pytest.raises(BagError, match='does not exist'):
        BagReader(tmp_path / 'nope')
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagError, match='metadata'):
        BagReader(tmp_path / 'empty_dir')
    bag = tmp_path / 'no_storage'
    shutil.copytree(good_bags['mcap'], bag)
    storage_file(bag).unlink()
    with pytest.raises(BagError, match='missing'):
        BagReader(bag)
    (tmp_path / 'x.txt').write_text('hello')
    with pytest.raises(BagError, match='Unrecognized storage format'):
        BagReader(tmp_path / 'x.txt')


@pytest.mark.parametrize('storage', STORAGES)
def test_truncated_bags(tmp_path: Path, good_bags: dict[str, Path], storage: str) -> None:
    assert read_everything(good_bags[storage]) == 2 * len(SMALL)
    size = storage_file(good_bags[storage]).stat().st_size
    for cut in (0, 8, 100, size // 2, size - 30, size - 1):
        bag = tmp_path / f'cut{cut}'
        shutil.copytree(good_bags[storage], bag)
        with open(storage_file(bag), 'r+b') as f:
            f.truncate(cut)
        with pytest.raises(BagError):
            read_everything(bag)


def test_count_mismatch_is_reported(tmp_path: Path, good_bags: dict[str, Path]) -> None:
    bag = tmp_path / 'bag'
    shutil.copytree(good_bags['mcap'], bag)
    meta = bag / 'metadata.yaml'
    n = 2 * len(SMALL)
    text = meta.read_text().replace(f'message_count: {n}\n', f'message_count: {n + 1}\n')
    assert text != meta.read_text()
    meta.write_text(text)
    with pytest.raises(BagError, match=f'lists {n + 1} messages but {n} were read'):
        read_everything(bag)


@st.composite
def corruptions(draw: st.DrawFn) -> tuple:
    target = draw(st.sampled_from(['storage', 'storage', 'storage', 'metadata']))
    kind = draw(st.sampled_from(['bytes', 'bytes', 'truncate', 'zeros']))
    return (target, kind, draw(st.integers(0, 2**31)),
            draw(st.lists(st.integers(0, 255), min_size=1, max_size=8)))


def corrupt(path: Path, kind: str, pos: int, values: list[int]) -> None:
    data = bytearray(path.read_bytes())
    if not data:
        return
    pos %= len(data)
    if kind == 'truncate':
        del data[pos:]
    elif kind == 'zeros':
        data[pos:pos + 16 * len(values)] = bytes(len(data[pos:pos + 16 * len(values)]))
    else:
        step = max(1, len(data) // 97)
        for k, v in enumerate(values):
            data[(pos + k * step) % len(data)] = v
    path.write_bytes(bytes(data))


def read_raw(path: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(path) as r:
        _ = r.topics, r.duration_ns
        return [(m.topic, m.stamp_ns, bytes(m.message)) for m in r.messages(raw=True)]


def layout(content: list[tuple[str, int, bytes]]) -> list[tuple[str, int]]:
    """What a corruption must not change unnoticed: the messages, their topics, order and
    sizes. (Values inside a message, payload bytes and sqlite3's stamp cells, carry no
    checksum in either storage as written here: a flipped one reads back silently.)"""
    return [(topic, len(data)) for topic, _, data in content]


def check_corruption(bag: Path, case: tuple) -> None:
    """A corruption is reported as a BagError with a message, or it left the bag's layout
    intact (see ``layout``); never another exception, never a silently shorter, longer or
    reshuffled bag."""
    target, kind, pos, values = case
    original = read_raw(bag)
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / 'bag'
        shutil.copytree(bag, copy)
        victim = copy / 'metadata.yaml' if target == 'metadata' else storage_file(copy)
        corrupt(victim, kind, pos, values)
        try:
            got = read_raw(copy)
        except BagError as exc:
            assert str(exc)  # a readable message, never any other exception type
            return
        assert layout(got) == layout(original), f'corruption {case} went undetected'
        if kind == 'truncate':  # nothing may be lost silently
            assert got == original, f'truncation {case} lost data silently'


def corrupt_settings(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


@pytest.mark.slow
@corrupt_settings(200)
@given(case=corruptions())
def test_random_corruption_mcap(good_bags: dict[str, Path], case: tuple) -> None:
    check_corruption(good_bags['mcap'], case)


@pytest.mark.slow
@corrupt_settings(80)
@given(case=corruptions())
def test_random_corruption_sqlite3(good_bags: dict[str, Path], case: tuple) -> None:
    check_corruption(good_bags['sqlite3'], case)
