"""rosbag2 directories (MCAP or sqlite3) written and read with ``rosbags`` (no rclpy).

A bag is what ``ros2 bag record`` writes in Jazzy: a directory with ``metadata.yaml``
(version 9) and one or more storage files ``<name>_<i>.mcap`` / ``<name>_<i>.db3``.
Messages are CDR with the ROS 2 Jazzy type definitions (``Stores.ROS2_JAZZY``).

``BagWriter`` writes into a hidden staging directory beside the target and renames it into
place at close, so a failed recording leaves no half-written bag under the target name
(a process killed outright leaves the hidden ``.<name>.partial-*`` directory).
rosbags' own writer produces one file; splitting opens one rosbags writer per file and
writes the combined ``metadata.yaml`` that lists them all, as rosbag2 does.

``BagReader`` turns every failure to read (missing, corrupt, truncated bag, undecodable
message) into a ``BagError`` with a readable message.
"""
from __future__ import annotations

import functools
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator, NamedTuple, Sequence

from rosbags.interfaces import (
    Connection,
    MessageDefinitionFormat,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.typesys import Stores, get_typestore, get_types_from_idl, get_types_from_msg
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

BAG_VERSION = 9  # rosbag2 metadata version written by Jazzy
ROS_DISTRO = 'jazzy'
STORAGES = {'mcap': (StoragePlugin.MCAP, '.mcap'), 'sqlite3': (StoragePlugin.SQLITE3, '.db3')}
# rmw's "infinite" duration as Jazzy's rosbag2 writes it into offered_qos_profiles
_INFINITE = QosTime(9223372036, 854775807)


class BagError(Exception):
    """A bag could not be written or read: missing, corrupt, truncated or inconsistent."""


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Return the shared ROS 2 Jazzy typestore: message classes, CDR (de)serialisation."""
    return get_typestore(Stores.ROS2_JAZZY)


def normalise_msgtype(msgtype: str) -> str:
    """'sensor_msgs/Image' or 'sensor_msgs/msg/Image' -> 'sensor_msgs/msg/Image'."""
    parts = msgtype.strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'message type must look like "pkg/msg/Type", got {msgtype!r}')
    return '/'.join(parts)


def qos_profile_yaml(depth: int = 10, reliable: bool = True,
                     transient_local: bool = False) -> str:
    """Return an ``offered_qos_profiles`` YAML string as Jazzy's rosbag2 writes it."""
    qos = Qos(QosHistory.KEEP_LAST, int(depth),
              QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
              QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
              _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)
    return _yaml_dump(dump_qos_v9([qos])).strip()


def _yaml_dump(obj: Any) -> str:
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(obj, out)
    return out.getvalue()


def _parse_qos_yaml(text: str | None) -> list[Qos]:
    if text is None or not text.strip():
        return []
    try:
        return parse_qos(text)
    except Exception as exc:  # rosbags raises ReaderError, or KeyError/TypeError on odd YAML
        raise ValueError(f'offered_qos_profiles is not a rosbag2 QoS profile list: '
                         f'{type(exc).__name__}: {exc}') from None


@dataclass
class _Topic:
    msgtype: str
    qos: list[Qos]
    count: int = 0


@dataclass
class _Split:
    """One storage file being written."""

    index: int
    writer: Writer
    connections: dict[str, Connection] = field(default_factory=dict)
    count: int = 0
    nbytes: int = 0
    start_ns: int = 2**63 - 1
    end_ns: int = 0


class BagWriter:
    """Writes a rosbag2 directory; a context manager (``close`` on success, else ``abort``).

    ``storage``: 'mcap' (Jazzy's default) or 'sqlite3'. ``max_bytes`` splits to a new file
    before a message that would take the current file's serialized payload past it (storage
    overhead is not counted, so files end up slightly larger); ``max_duration_s`` splits
    before a message stamped that long after the file's first message. A file holds at least
    one message. Every file carries all the topics added so far.
    """

    def __init__(self, path: str | os.PathLike[str], storage: str = 'mcap',
                 max_bytes: int | None = None, max_duration_s: float | None = None) -> None:
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {sorted(STORAGES)}, got {storage!r}')
        if max_bytes is not None and (isinstance(max_bytes, bool) or int(max_bytes) <= 0):
            raise ValueError(f'max_bytes must be a positive integer or None, got {max_bytes!r}')
        if max_duration_s is not None and not (0.0 < float(max_duration_s) < math.inf):
            raise ValueError(f'max_duration_s must be positive and finite or None, '
                             f'got {max_duration_s!r}')
        self.path = Path(path)
        self.storage = storage
        self.max_bytes = None if max_bytes is None else int(max_bytes)
        self.max_duration_ns = (None if max_duration_s is None
                                else int(round(float(max_duration_s) * 1e9)))
        self._plugin, self._suffix = STORAGES[storage]
        self._staging: Path | None = None
        self._split: _Split | None = None
        self._files: list[dict[str, Any]] = []
        self._topics: dict[str, _Topic] = {}
        self._closed = False

    # -- life cycle -------------------------------------------------------------------------

    def __enter__(self) -> 'BagWriter':
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @property
    def is_open(self) -> bool:
        return self._staging is not None

    def open(self) -> None:
        """Create the staging directory and the first storage file."""
        if self._staging is not None or self._closed:
            raise BagError(f'bag writer for {self.path} was already opened')
        if self.path.exists():
            raise BagError(f'{self.path} exists already; a bag is never overwritten')
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.partial-',
                                                  dir=parent))
            self._start_split()
        except Exception as exc:
            self.abort()
            raise BagError(f'cannot create bag {self.path}: {exc}') from exc

    def _start_split(self) -> None:
        assert self._staging is not None
        index = len(self._files)
        name = f'{self.path.name}_{index}'
        writer = Writer(self._staging / '.parts' / name, version=BAG_VERSION,
                        storage_plugin=self._plugin)
        writer.open()
        self._split = _Split(index, writer)
        for topic in self._topics:
            self._add_connection(topic)

    def _add_connection(self, topic: str) -> None:
        assert self._split is not None
        info = self._topics[topic]
        self._split.connections[topic] = self._split.writer.add_connection(
            topic, info.msgtype, typestore=typestore(), offered_qos_profiles=info.qos)

    def _finish_split(self) -> None:
        split, self._split = self._split, None
        assert split is not None and self._staging is not None
        split.writer.close()
        name = f'{self.path.name}_{split.index}{self._suffix}'
        part_dir = self._staging / '.parts' / f'{self.path.name}_{split.index}'
        (part_dir / name).replace(self._staging / name)
        shutil.rmtree(part_dir)
        empty = split.count == 0
        self._files.append({
            'path': name,
            'starting_time': {'nanoseconds_since_epoch': 0 if empty else split.start_ns},
            'duration': {'nanoseconds': 0 if empty else split.end_ns - split.start_ns},
            'message_count': split.count,
        })

    def close(self) -> None:
        """Finish the last file, write metadata.yaml and move the bag into place."""
        if self._staging is None:
            raise BagError(f'bag writer for {self.path} is not open')
        try:
            self._finish_split()
            shutil.rmtree(self._staging / '.parts', ignore_errors=True)
            (self._staging / 'metadata.yaml').write_text(_yaml_dump(self._metadata()), 'utf8')
            if self.path.exists():
                raise BagError(f'{self.path} appeared while recording; not overwriting it')
            self._staging.rename(self.path)
        except BagError:
            self.abort()
            raise
        except Exception as exc:
            self.abort()
            raise BagError(f'cannot finish bag {self.path}: {type(exc).__name__}: {exc}'
                           ) from exc
        self._staging = None
        self._closed = True

    def abort(self) -> None:
        """Drop everything written so far; the target path is left untouched."""
        split, self._split = self._split, None
        if split is not None:
            try:
                split.writer.abort()
            except Exception:  # the storage may be broken already; it is deleted next
                pass
        staging, self._staging = self._staging, None
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        self._closed = True

    def _metadata(self) -> dict[str, Any]:
        count = sum(f['message_count'] for f in self._files)
        starts = [f['starting_time']['nanoseconds_since_epoch'] for f in self._files
                  if f['message_count']]
        ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                for f in self._files if f['message_count']]
        start = min(starts) if starts else 0
        return {'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': self.storage,
            'relative_file_paths': [f['path'] for f in self._files],
            'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': topic,
                    'type': info.msgtype,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9(info.qos),
                    'type_description_hash': typestore().hash_rihs01(info.msgtype)},
                 'message_count': info.count}
                for topic, info in self._topics.items()],
            'compression_format': '',
            'compression_mode': '',
            'files': self._files,
            'custom_data': {},
            'ros_distro': ROS_DISTRO,
        }}

    # -- writing ----------------------------------------------------------------------------

    def add_topic(self, name: str, msgtype: str, qos_profiles_yaml: str | None = None) -> None:
        """Declare a topic (in every file from the current one on).

        ``msgtype`` like 'sensor_msgs/msg/Image' (a Jazzy type); ``qos_profiles_yaml``:
        offered_qos_profiles as rosbag2 writes them (see ``qos_profile_yaml``), None for none.
        """
        if self._split is None:
            raise BagError(f'bag writer for {self.path} is not open')
        if not name:
            raise ValueError('topic name must not be empty')
        if name in self._topics:
            raise ValueError(f'topic {name!r} was already added '
                             f'(as {self._topics[name].msgtype})')
        mt = normalise_msgtype(msgtype)
        if mt not in typestore().types:
            raise ValueError(f'unknown message type {msgtype!r} (not in the ROS 2 Jazzy '
                             'typestore)')
        self._topics[name] = _Topic(mt, _parse_qos_yaml(qos_profiles_yaml))
        self._add_connection(name)

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of the topics added so far."""
        return {k: v.msgtype for k, v in self._topics.items()}

    @property
    def n_files(self) -> int:
        """Storage files so far, the one being written included."""
        return len(self._files) + (self._split is not None)

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        """Write one message received at ``stamp_ns`` (integer nanoseconds, >= 0).

        ``message``: a rosbags message object of the topic's type, or its CDR bytes.
        A message that cannot be serialized raises before anything is written.
        """
        if self._split is None:
            raise BagError(f'bag writer for {self.path} is not open')
        info = self._topics.get(topic)
        if info is None:
            raise ValueError(f'topic {topic!r} was not added; added: {sorted(self._topics)}')
        if isinstance(stamp_ns, bool) or int(stamp_ns) != stamp_ns or not \
                0 <= int(stamp_ns) < 2**63:
            raise ValueError(f'stamp_ns must be an integer in [0, 2**63), got {stamp_ns!r}')
        stamp_ns = int(stamp_ns)
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
        else:
            got = getattr(message, '__msgtype__', type(message).__name__)
            if got != info.msgtype:
                raise ValueError(f'topic {topic!r} carries {info.msgtype}, got {got} (pass an '
                                 'rclpy message as rclpy.serialization.serialize_message '
                                 'bytes)')
            try:
                data = bytes(typestore().serialize_cdr(message, info.msgtype))
            except Exception as exc:
                raise ValueError(f'cannot serialize {info.msgtype} for {topic!r}: '
                                 f'{type(exc).__name__}: {exc}') from exc
        if self._needs_split(stamp_ns, len(data)):
            try:
                self._finish_split()
                self._start_split()
            except Exception as exc:
                self.abort()
                raise BagError(f'cannot start a new file of bag {self.path}: {exc}') from exc
        split = self._split
        assert split is not None
        split.writer.write(split.connections[topic], stamp_ns, data)
        split.count += 1
        split.nbytes += len(data)
        split.start_ns = min(split.start_ns, stamp_ns)
        split.end_ns = max(split.end_ns, stamp_ns)
        info.count += 1

    def _needs_split(self, stamp_ns: int, nbytes: int) -> bool:
        s = self._split
        if s is None or s.count == 0:
            return False
        if self.max_bytes is not None and s.nbytes + nbytes > self.max_bytes:
            return True
        return self.max_duration_ns is not None and stamp_ns - s.start_ns >= self.max_duration_ns


def _check_sqlite_size(path: Path) -> None:
    """Raise BagError when a .db3 file is shorter than its header says (a truncated copy).

    SQLite itself reads a short last page without complaint when no row lives in the
    missing bytes, so the reader would not notice.
    """
    with path.open('rb') as f:
        head = f.read(100)
    if len(head) < 100 or not head.startswith(b'SQLite format 3\0'):
        return  # the storage plugin has already rejected or will reject it
    page = int.from_bytes(head[16:18], 'big')
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], 'big')
    valid = head[24:28] == head[92:96] and pages > 0  # the in-header size is trustworthy
    size = path.stat().st_size
    if valid and size < page * pages:
        raise BagError(f'{path} is truncated: {size} bytes, its header says {pages} pages '
                       f'of {page} bytes')


class TopicSummary(NamedTuple):
    """A topic of a bag: message type, message count and offered QoS (rosbag2 YAML)."""

    msgtype: str
    count: int
    qos_profiles_yaml: str


class BagMessage(NamedTuple):
    """One message of a bag: ``message`` is decoded (rosbags object) or CDR bytes (raw)."""

    topic: str
    msgtype: str
    stamp_ns: int
    message: Any


class BagReader:
    """Reads a rosbag2 directory (or a single .mcap / .db3 file); opens on construction.

    Use as a context manager or call ``close``. Every failure raises ``BagError``.
    """

    def __init__(self, path: str | os.PathLike[str], check_counts: bool = True) -> None:
        self.path = Path(path)
        self.check_counts = check_counts
        if not self.path.exists():
            raise BagError(f'bag {self.path} does not exist')
        self._reader: Reader | None = None
        self._typestore = typestore()
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:
            raise BagError(self._describe('cannot open bag', exc)) from exc
        self._reader = reader
        try:
            self._load()
        except Exception as exc:
            self.close()
            if isinstance(exc, BagError):
                raise
            raise BagError(self._describe('cannot read bag metadata', exc)) from exc

    def _describe(self, what: str, exc: BaseException) -> str:
        return f'{what} {self.path}: {type(exc).__name__}: {exc}'

    def _load(self) -> None:
        r = self._reader
        assert r is not None
        self._connections: list[Connection] = list(r.connections)
        # (msgtype, count, QoS list); the QoS YAML is only rendered when asked for
        self._topic_info = {topic: (str(info.msgtype), int(info.msgcount),
                                    list(info.connections[0].ext.offered_qos_profiles)
                                    if info.connections else [])
                            for topic, info in r.topics.items()}
        self._topics: dict[str, TopicSummary] | None = None
        self._message_count = int(r.message_count)
        self._start = int(r.start_time)
        self._end = int(r.end_time)  # rosbags: one past the last stamp
        storage = r.storage
        storages = getattr(storage, 'storages', [storage])
        self.storage = 'mcap' if storages and isinstance(storages[0], McapReader) \
            else 'sqlite3'
        self.files = [Path(str(getattr(s, 'path', ''))).name for s in storages]
        if self.storage == 'sqlite3':
            for s in storages:
                _check_sqlite_size(Path(str(s.path)))
        missing = sorted({c.msgtype for c in self._connections}
                         - set(self._typestore.types))
        if missing:
            self._register(missing)

    def _register(self, msgtypes: Sequence[str]) -> None:
        """Register types the Jazzy store lacks from the definitions the bag embeds."""
        store = get_typestore(Stores.ROS2_JAZZY)
        for conn in self._connections:
            if conn.msgtype not in msgtypes or not conn.msgdef.data:
                continue
            try:
                if conn.msgdef.format == MessageDefinitionFormat.IDL:
                    types = get_types_from_idl(conn.msgdef.data)
                else:
                    types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
                store.register(types)
            except Exception:  # undecodable then: messages(raw=False) reports it per message
                continue
        self._typestore = store

    def close(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            try:
                reader.close()
            except Exception:  # a broken storage may fail to close; nothing is left to do
                pass

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- summary ----------------------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicSummary]:
        """Topic name -> TopicSummary(msgtype, count, qos_profiles_yaml)."""
        if self._topics is None:
            self._topics = {
                topic: TopicSummary(mt, n, _yaml_dump(dump_qos_v9(qos)).strip() if qos else '')
                for topic, (mt, n, qos) in self._topic_info.items()}
        return dict(self._topics)

    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def start_ns(self) -> int:
        """Stamp of the first message (0 for an empty bag)."""
        return self._start if self._message_count else 0

    @property
    def end_ns(self) -> int:
        """Stamp of the last message (0 for an empty bag)."""
        return self._end - 1 if self._message_count else 0

    @property
    def duration_ns(self) -> int:
        """Last minus first message stamp."""
        return self.end_ns - self.start_ns

    # -- messages ---------------------------------------------------------------------------

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None, raw: bool = False) -> Iterator[BagMessage]:
        """Iterate the messages in [start_ns, stop_ns) of ``topics`` (all when None).

        In stamp order within each file; decoded to rosbags objects unless ``raw`` (then
        ``message`` is the CDR bytes). A complete pass checks the count against the metadata.
        """
        if self._reader is None:
            raise BagError(f'bag {self.path} is closed')
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := wanted - set(self._topic_info)):
            raise BagError(f'bag {self.path} has no topics {sorted(unknown)}; '
                           f'it has {sorted(self._topic_info)}')
        conns = [c for c in self._connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        full = wanted is None and start_ns is None and stop_ns is None
        n = 0
        try:
            it = self._reader.messages(conns, start_ns, stop_ns)
        except Exception as exc:
            raise BagError(self._describe('cannot read messages of', exc)) from exc
        while True:
            try:
                conn, stamp, data = next(it)
            except StopIteration:
                break
            except Exception as exc:
                raise BagError(self._describe(f'corrupt or truncated after {n} messages:',
                                              exc)) from exc
            if raw:
                msg: Any = bytes(data)
            else:
                try:
                    msg = self._typestore.deserialize_cdr(data, conn.msgtype)
                except Exception as exc:
                    raise BagError(f'bag {self.path}: message {n} on {conn.topic} at '
                                   f'{stamp} ns does not decode as {conn.msgtype}: '
                                   f'{type(exc).__name__}: {exc}') from exc
            n += 1
            yield BagMessage(conn.topic, conn.msgtype, int(stamp), msg)
        if full and self.check_counts and n != self._message_count:
            raise BagError(f'bag {self.path}: metadata lists {self._message_count} messages '
                           f'but {n} were read (truncated or inconsistent bag)')
