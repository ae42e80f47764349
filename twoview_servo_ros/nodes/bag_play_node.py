"""``bag_play``: publish a rosbag2 directory's topics with the original timing.

Plays bags written by ``bag_record`` or by a real ``ros2 bag record`` (MCAP or sqlite3,
split or not). Messages are published as the CDR bytes stored in the bag (nothing is
decoded); a topic whose type has no Python message class here is skipped with a warning.

Node parameters:

``bag``: the bag directory (or a single .mcap / .db3 file).
``rate``: playback speed factor (2.0: twice as fast). ``start_offset_s``: skip the first
  seconds of the bag. ``wait_for_subscribers_s``: wait up to this long until every played
  topic has a subscriber, then ``READER_SETTLE_S`` for the readers to match; ``delay_s``:
  then wall seconds to wait before playing.
``loop``: start again at the end. ``topics``: play only these (empty: all).
``remap``: list of ``from:=to`` topic renames (names with or without the leading slash).
``clock``: publish /clock (rosgraph_msgs/Clock) from the bag's time at ``clock_rate_hz``
  and just before each message; the bag's own /clock, if any, is then not played.
``exit_when_done``: shut the node down after the last message (ros2 bag play does).

QoS comes from the bag's ``offered_qos_profiles``: reliable (transient-local) only when every
recorded offer was reliable (transient-local), depth the largest recorded depth (at least
10 for volatile topics); reliable, volatile, depth 10 when the bag has no QoS for a topic.
Message times are the bag's receive stamps; playback keeps their spacing divided by ``rate``
on the wall clock.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Optional

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2.metadata import parse_qos
from rosgraph_msgs.msg import Clock

from ..core import schema
from ..wire.bag import BagError, BagReader
from . import conversions as conv
from .bag_record_node import message_class
from .common import declare_node_params, run_node

CLOCK_TOPIC = '/clock'
# Once every played topic has a subscriber, wait this long before the first message: the
# publisher matches a reader before the reader has matched the publisher, and a volatile
# reader drops what arrives in between. 0.2 s lost the first message of two topics on a
# loaded machine (the bag round-trip test, beside a sweep on both cores).
READER_SETTLE_S = 1.0


def parse_remaps(remaps: list[str]) -> dict[str, str]:
    """``['a:=b', '/c:=/d']`` -> {'/a': '/b', '/c': '/d'}; ``ValueError`` on a bad entry."""
    out = {}
    for r in remaps:
        src, sep, dst = str(r).partition(':=')
        if not sep or not src.strip() or not dst.strip():
            raise ValueError(f'remap {r!r} must look like "from:=to"')
        out[absolute(src.strip())] = absolute(dst.strip())
    return out


def absolute(name: str) -> str:
    return name if name.startswith('/') else '/' + name


def qos_from_offers(yaml_text: str) -> QoSProfile:
    """Return a publisher QoS from a bag topic's ``offered_qos_profiles`` (see the module doc)."""
    offers = parse_qos(yaml_text) if yaml_text and yaml_text.strip() else []
    if not offers:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    reliable = all(o.reliability == QosReliability.RELIABLE for o in offers)
    latched = all(o.durability == QosDurability.TRANSIENT_LOCAL for o in offers)
    depth = max([int(o.depth) for o in offers] + [1])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=depth if latched else max(depth, 10),
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


class BagPlayNode(Node):
    """Publishes a bag from a playback thread; the executor only serves the node's graph."""

    def __init__(self, **kwargs) -> None:
        super().__init__('bag_play', **kwargs)
        own = declare_node_params(self, schema.PLAY)
        path = own['bag']
        self.rate = float(own['rate'])
        self.start_offset_s = float(own['start_offset_s'])
        self.delay_s = float(own['delay_s'])
        self.wait_subs_s = float(own['wait_for_subscribers_s'])
        self.loop = bool(own['loop'])
        self.publish_clock = bool(own['clock'])
        self.clock_rate_hz = float(own['clock_rate_hz'])
        remap = own['remap']
        only = own['topics']
        self.exit_when_done = bool(own['exit_when_done'])
        if not path:
            raise ValueError('parameter "bag" (the bag directory) is required')
        if not (self.rate > 0.0 and self.rate < float('inf')):
            raise ValueError(f'rate must be positive, got {self.rate!r}')
        if min(self.start_offset_s, self.delay_s, self.wait_subs_s) < 0.0 \
                or self.clock_rate_hz <= 0.0:
            raise ValueError('start_offset_s, delay_s and wait_for_subscribers_s must be '
                             '>= 0, clock_rate_hz > 0')
        self.remaps = parse_remaps([r for r in remap if str(r).strip()])
        only_set = {absolute(str(t).strip()) for t in only if str(t).strip()}
        self.reader = BagReader(path)
        self.error: Optional[str] = None
        self.published = 0
        self._last_clock = -1
        self.loops_done = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self.pubs: dict[str, Any] = {}
        self.clock_pub = (self.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(depth=10))
                          if self.publish_clock else None)
        for topic, info in self.reader.topics.items():
            if only_set and absolute(topic) not in only_set:
                continue
            if self.publish_clock and absolute(topic) == CLOCK_TOPIC:
                self.get_logger().info("not playing the bag's /clock: clock:=true publishes it")
                continue
            try:
                cls = message_class(info.msgtype)
            except (ImportError, ValueError) as exc:
                self.get_logger().warn(f'skipping {topic}: {exc}')
                continue
            qos = qos_from_offers(info.qos_profiles_yaml)
            out = self.remaps.get(absolute(topic), topic)
            self.pubs[topic] = self.create_publisher(cls, out, qos)
            self.get_logger().info(
                f'{topic} -> {out} ({info.msgtype}, {info.count} messages, '
                f'{qos.reliability.name.lower()}, {qos.durability.name.lower()})')
        if not self.pubs:
            self.reader.close()
            raise ValueError(f'bag {path} has no topic that can be played')
        self._thread = threading.Thread(target=self._play_guarded, name='bag_play',
                                        daemon=True)
        self._thread.start()

    # -- playback ------------------------------------------------------------------------
    def _publish_clock(self, ns: int) -> None:
        """Publish /clock at ``ns`` unless that would step it back (within one pass)."""
        if self.clock_pub is None or ns <= self._last_clock:
            return
        self.clock_pub.publish(Clock(clock=conv.ns_to_stamp(ns)))
        self._last_clock = int(ns)

    def _wait_until(self, wall_target: float, wall0: float, bag0: int, next_ns: int) -> bool:
        """Sleep until ``wall_target`` (monotonic), ticking /clock; False when stopped."""
        period = 1.0 / self.clock_rate_hz
        while True:
            now = time.monotonic()
            if now >= wall_target:
                return not self._stop.is_set()
            if self._stop.wait(min(wall_target - now, period) if self.clock_pub
                               else wall_target - now):
                return False
            if self.clock_pub is not None:  # never past the message about to be published
                elapsed = int((time.monotonic() - wall0) * self.rate * 1e9)
                self._publish_clock(min(bag0 + elapsed, next_ns))

    def _play_once(self) -> bool:
        start = self.reader.start_ns + int(round(self.start_offset_s * 1e9))
        wall0 = time.monotonic()
        self._last_clock = -1  # a new pass starts the clock again from the bag's start
        for m in self.reader.messages(topics=list(self.pubs), start_ns=start, raw=True):
            target = wall0 + max(m.stamp_ns - start, 0) * 1e-9 / self.rate
            if not self._wait_until(target, wall0, start, m.stamp_ns):
                return False
            self._publish_clock(m.stamp_ns)
            self.pubs[m.topic].publish(m.message)
            self.published += 1
        return True

    def _wait_for_subscribers(self) -> bool:
        end = time.monotonic() + self.wait_subs_s
        while time.monotonic() < end:
            if all(p.get_subscription_count() > 0 for p in self.pubs.values()):
                return not self._stop.wait(READER_SETTLE_S)  # the readers' side must match too
            if self._stop.wait(0.05):
                return False
        missing = sorted(t for t, p in self.pubs.items() if p.get_subscription_count() == 0)
        self.get_logger().warn(f'playing although {missing} have no subscriber')
        return True

    def _play_guarded(self) -> None:
        try:
            if self.wait_subs_s and not self._wait_for_subscribers():
                return
            if self.delay_s and self._stop.wait(self.delay_s):
                return
            while not self._stop.is_set():
                if not self._play_once():
                    return
                self.loops_done += 1
                if not self.loop:
                    break
            self.get_logger().info(f'played {self.published} messages')
        except BagError as exc:
            self.error = str(exc)
            self.get_logger().error(f'playback stopped: {exc}')
        except Exception as exc:  # the context going away under the publishers
            if not self._stop.is_set():
                self.error = f'{type(exc).__name__}: {exc}'
                self.get_logger().error(f'playback stopped: {self.error}')
        finally:
            self.done.set()
            if self.exit_when_done and not self._stop.is_set():
                # external shutdown: the spin loop of run_node ends, then destroy_node runs
                rclpy.try_shutdown(context=self.context)

    def destroy_node(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)
        self.reader.close()
        super().destroy_node()


def main(args: Optional[list[str]] = None) -> int:
    made: list[BagPlayNode] = []

    def make() -> BagPlayNode:
        made.append(BagPlayNode())
        return made[-1]

    try:
        rc = run_node(make, args)
    except (BagError, ValueError) as exc:
        print(f'bag_play: error: {exc}', file=sys.stderr)
        return 1
    if made and made[0].error:
        print(f'bag_play: error: {made[0].error}', file=sys.stderr)
        return 1
    return rc


if __name__ == '__main__':
    raise SystemExit(main())
