"""bag_play keeps the bag's spacing, divided by ``rate``, and ticks /clock between messages
(nodes/bag_play_node.py), on a fake clock: the pacing without a wall-time threshold (the
node-process test, test_bag_nodes.py, checks the messages and the topics). No DDS: the
playback loop runs on a stand-in for the node."""
from types import MethodType, SimpleNamespace

import pytest

from twoview_servo_ros.nodes import bag_play_node as B
from twoview_servo_ros.nodes import conversions as conv

S = 1_000_000_000
START_NS = 50 * S
STAMPS_S = (0.0, 0.1, 0.25, 0.4, 1.0)  # after the bag's start


def play(monkeypatch, rate=1.0, start_offset_s=0.0, clock_rate_hz=None):
    """One pass of ``BagPlayNode._play_once``: (fake time, stamp s) of each message
    published, and (fake time, /clock s) of each clock tick."""
    now = [10.0]
    published, ticks = [], []

    class Stop:
        def is_set(self):
            return False

        def wait(self, timeout):  # sleeping is the fake clock moving on
            now[0] += timeout
            return False

    class Reader:
        start_ns = START_NS

        def messages(self, topics, start_ns, raw):
            for s in STAMPS_S:
                stamp = START_NS + round(s * S)
                if stamp >= start_ns:
                    yield SimpleNamespace(topic='/t', stamp_ns=stamp, message=s)

    def publish_clock(msg):
        ticks.append((now[0] - 10.0, conv.stamp_to_sec(msg.clock) - START_NS / S))

    node = SimpleNamespace(
        reader=Reader(), start_offset_s=start_offset_s, rate=rate, _stop=Stop(),
        pubs={'/t': SimpleNamespace(publish=lambda m: published.append((now[0] - 10.0, m)))},
        clock_pub=SimpleNamespace(publish=publish_clock) if clock_rate_hz else None,
        clock_rate_hz=clock_rate_hz or 40.0, _last_clock=-1, published=0)
    for name in ('_play_once', '_wait_until', '_publish_clock'):
        setattr(node, name, MethodType(getattr(B.BagPlayNode, name), node))
    monkeypatch.setattr(B, 'time', SimpleNamespace(monotonic=lambda: now[0]))
    assert node._play_once()
    assert node.published == len(published)
    return published, ticks


@pytest.mark.parametrize('rate', [1.0, 2.0, 0.5])
def test_messages_keep_the_bag_spacing_over_rate(monkeypatch, rate):
    published, _ = play(monkeypatch, rate=rate)
    assert [m for _, m in published] == list(STAMPS_S)
    assert [t for t, _ in published] == pytest.approx([s / rate for s in STAMPS_S])


def test_a_start_offset_skips_and_shifts(monkeypatch):
    published, _ = play(monkeypatch, start_offset_s=0.2)
    assert [m for _, m in published] == [0.25, 0.4, 1.0]
    assert [t for t, _ in published] == pytest.approx([0.05, 0.2, 0.8])


def test_clock_ticks_between_messages_and_never_runs_ahead(monkeypatch):
    published, ticks = play(monkeypatch, rate=2.0, clock_rate_hz=20.0)
    times = [t for t, _ in ticks]
    clock = [c for _, c in ticks]
    assert clock == sorted(clock) and len(set(clock)) == len(clock)  # never back, no repeats
    # the gap of 0.3 s wall (0.6 s of bag at rate 2) before the last message is ticked at
    # 20 Hz, the bag time running at twice the wall time
    gap = [(t, c) for t, c in ticks if 0.2 < t < 0.5]
    assert len(gap) >= 5 and all(c == pytest.approx(2.0 * t) for t, c in gap)
    for t_pub, stamp in published:  # the clock never passes a message not yet published
        assert all(c <= stamp + 1e-9 for t, c in ticks if t <= t_pub)
    assert set(STAMPS_S) <= {round(c, 9) for c in clock}  # each message's own time is ticked
    assert times == sorted(times)
