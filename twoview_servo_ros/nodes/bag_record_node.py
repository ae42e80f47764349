"""``bag_record``: record topics into a rosbag2 directory (``ros2 bag record`` without rosbag2).

Node parameters:

``topics`` (string array): the topics to record, each ``name`` (type discovered from the
  graph) or ``name:pkg/msg/Type`` (subscribed at once, before any publisher exists). Relative
  names resolve in the node's namespace; the bag stores the absolute names. Default:
  camera/image_raw, camera/camera_info, cmd_vel, servo/state, two_view/geometry, odom, clock.
``output``: the bag directory to create (never overwritten; default ``rosbag2_<UTC time>``).
``storage``: ``mcap`` (Jazzy's default) or ``sqlite3``. ``max_bytes`` / ``max_duration_s``:
  split to a new storage file past that size / duration (0: never).
``discovery_period_s``: how often the graph is searched for topics not subscribed yet.

Messages are taken serialized (``raw=True`` subscriptions) and written as they came: nothing
is decoded. The stamp of each message is its receive time on the node's clock (wall time,
or /clock under ``use_sim_time``), as rosbag2 does. The subscription QoS is adapted to the
publishers found (reliable / transient-local only when every publisher offers it, as
rosbag2 does; reliable and volatile when none is known yet, subscribed again best-effort if
the publishers that then appear are best-effort), with a deep history so a burst of images
is not dropped. A topic enters the bag at its first message, with the QoS its
publishers offer then (``offered_qos_profiles`` in metadata.yaml). Types outside the ROS 2
Jazzy typestore are skipped with a warning.

The bag is written to a hidden staging directory and moved into place when the node is
destroyed (SIGINT, SIGTERM or shutdown), so an interrupted recording never leaves a
half-written bag under ``output``.
"""
from __future__ import annotations

import importlib
import sys
import time
from typing import Any, Optional

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import schema
from ..wire.bag import BagError, BagWriter, qos_profile_yaml, typestore
from ..wire.bag.io import normalise_msgtype
from .common import declare_node_params, run_node, steady_clock

SUBSCRIPTION_DEPTH = 100


def parse_topic_spec(spec: str) -> tuple[str, Optional[str]]:
    """``'name'`` -> (name, None); ``'name:pkg/msg/Type'`` -> (name, 'pkg/msg/Type')."""
    spec = spec.strip()
    name, sep, msgtype = spec.partition(':')
    if not name:
        raise ValueError(f'topic spec {spec!r} has no topic name')
    if not sep:
        return name, None
    return name, normalise_msgtype(msgtype)


def message_class(msgtype: str) -> Any:
    """'sensor_msgs/msg/Image' -> the rclpy message class; ``ImportError`` when absent."""
    pkg, kind, name = normalise_msgtype(msgtype).split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ImportError, AttributeError) as exc:
        raise ImportError(f'no Python message class for {msgtype} ({exc})') from None


def adapted_qos(offers: list[QoSProfile], depth: int = SUBSCRIPTION_DEPTH) -> QoSProfile:
    """Return a subscription QoS that matches every offer (rosbag2's adaptation rule)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE
                                    for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                   for o in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable or not offers
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def offers_yaml(offers: list[QoSProfile]) -> str:
    """Convert rclpy QoS offers to rosbag2 ``offered_qos_profiles`` YAML (one per offer)."""
    parts = [qos_profile_yaml(depth=max(int(o.depth), 1),
                              reliable=o.reliability == ReliabilityPolicy.RELIABLE,
                              transient_local=o.durability == DurabilityPolicy.TRANSIENT_LOCAL)
             for o in offers]
    return '\n'.join(parts)


class BagRecordNode(Node):
    """Subscribes the chosen topics serialized and writes each message into a BagWriter."""

    def __init__(self, **kwargs) -> None:
        super().__init__('bag_record', **kwargs)
        own = declare_node_params(self, schema.RECORD)  # storage: mcap or sqlite3
        topics = own['topics']
        output = own['output']
        storage = own['storage']
        max_bytes = int(own['max_bytes'])
        max_duration = float(own['max_duration_s'])
        period = float(own['discovery_period_s'])
        if max_bytes < 0 or max_duration < 0:
            raise ValueError('max_bytes and max_duration_s must be >= 0')
        self.wanted: dict[str, Optional[str]] = {}
        for spec in topics:
            name, msgtype = parse_topic_spec(str(spec))
            self.wanted[self.resolve_topic_name(name)] = msgtype
        if not self.wanted:
            raise ValueError('no topics to record')
        self.output = output or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S', time.gmtime())
        self.writer = BagWriter(self.output, storage=storage, max_bytes=max_bytes or None,
                                max_duration_s=max_duration or None)
        self.writer.open()
        self.counts: dict[str, int] = {}
        self.write_errors = 0
        self._subs: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._guessed: set[str] = set()
        for name, msgtype in self.wanted.items():
            if msgtype is not None:
                self._subscribe(name, msgtype)
        self._discover()
        self._timer = self.create_timer(max(period, 0.01), self._discover, clock=steady_clock())
        self.get_logger().info(f'recording {sorted(self.wanted)} into {self.output} '
                               f'({storage})')

    # -- subscriptions -------------------------------------------------------------------
    def _offers(self, name: str) -> list[QoSProfile]:
        return [i.qos_profile for i in self.get_publishers_info_by_topic(name)]

    def _skip(self, name: str, why: str) -> None:
        if name not in self._skipped:
            self._skipped.add(name)
            self.get_logger().warn(f'not recording {name}: {why}')

    def _subscribe(self, name: str, msgtype: str) -> None:
        if msgtype not in typestore().types:
            self._skip(name, f'{msgtype} is not a ROS 2 Jazzy type known to the bag writer')
            return
        try:
            cls = message_class(msgtype)
        except ImportError as exc:
            self._skip(name, str(exc))
            return
        offers = self._offers(name)
        qos = adapted_qos(offers)
        if not offers:
            self._guessed.add(name)  # subscribed before any publisher: checked in _discover
        self._subs[name] = self.create_subscription(
            cls, name, lambda data, n=name, t=msgtype: self._on_message(n, t, data), qos,
            raw=True)
        self.get_logger().info(f'subscribed {name} ({msgtype}, '
                               f'{qos.reliability.name.lower()}, {qos.durability.name.lower()})')

    def _discover(self) -> None:
        for name in list(self._guessed):
            offers = self._offers(name)
            if not offers:
                continue
            self._guessed.discard(name)
            if adapted_qos(offers).reliability == ReliabilityPolicy.BEST_EFFORT:
                # a reliable reader never matches a best-effort writer: subscribe again
                self.destroy_subscription(self._subs.pop(name))
                self._subscribe(name, self.wanted[name] or '')
        pending = [n for n in self.wanted if n not in self._subs and n not in self._skipped]
        if not pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for name in pending:
            types = graph.get(name)
            if not types:
                continue
            if len(types) > 1:
                self.get_logger().warn(f'{name} has several types {types}: recording {types[0]}')
            self._subscribe(name, normalise_msgtype(types[0]))

    # -- writing -------------------------------------------------------------------------
    def _on_message(self, name: str, msgtype: str, data: bytes) -> None:
        if not self.writer.is_open:
            return
        stamp = self.get_clock().now().nanoseconds
        try:
            if name not in self.writer.topics:
                self.writer.add_topic(name, msgtype, offers_yaml(self._offers(name)) or None)
            self.writer.write(name, max(int(stamp), 0), data)
        except (BagError, ValueError) as exc:
            self.write_errors += 1
            self.get_logger().error(f'cannot write a message of {name}: {exc}',
                                    throttle_duration_sec=2.0)
            return
        self.counts[name] = self.counts.get(name, 0) + 1

    def close(self) -> None:
        """Finish the bag (idempotent); errors are logged, the staging directory removed."""
        if not self.writer.is_open:
            return
        for sub in list(self._subs.values()):
            try:
                self.destroy_subscription(sub)
            except Exception:  # the context may be shut down already; the bag matters more
                pass
        self._subs.clear()
        try:
            self.writer.close()
        except BagError as exc:
            self.get_logger().error(f'bag {self.output} could not be finished: {exc}')
            return
        total = sum(self.counts.values())
        self.get_logger().info(f'bag {self.output}: {total} messages '
                               f'{dict(sorted(self.counts.items()))}')

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: Optional[list[str]] = None) -> int:
    try:
        return run_node(BagRecordNode, args)
    except (BagError, ValueError) as exc:
        print(f'bag_record: error: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    raise SystemExit(main())
