"""rosbag2 bags without rosbag2: write, inspect and replay them with the `rosbags` library.

Bags written here look like Jazzy's rosbag2 bags (metadata.yaml version 9, `ros_distro:
jazzy`, storage file NAME_0.mcap or NAME_0.db3; readable by the real `ros2 bag play/info` of
Jazzy and later): each topic carries its type name, the RIHS01 type hash (metadata.yaml
`type_description_hash`, MCAP channel metadata `topic_type_hash`) and the message definition,
taken from rosbags' Jazzy type store plus the workspace's own interfaces (help_msgs) parsed
from their installed .msg files. Older bags (version 8, NAME.mcap) are read as before.

Plain API (no rclpy import), for scripts such as the trial runner::

    from ros2_lite import bag

    store = bag.register_workspace_types()        # Jazzy types + help_msgs etc.
    with bag.BagRecorder('trial_01', storage='mcap') as rec:   # or storage='sqlite3'
        rec.add_topic('/help/requests', 'help_msgs/msg/HelpRequest')
        rec.write('/help/requests', cdr_bytes, timestamp_ns)   # bytes from a raw
        ...                                                     # subscription or
                                                                # rclpy.serialization
    info = bag.read_info('trial_01')               # BagInfo: counts, start, duration
    print(bag.format_info(info))                   # the `ros2 bag info` text
    for topic, type_name, stamp_ns, data in bag.iter_messages('trial_01'): ...

Replay needs rclpy and lives in ros2_lite.bag_ros; ``bag.play(path, rate=1.0,
loop=False)`` is the same call, importable from here. Recording live topics from inside
an rclpy node: ``ros2_lite.bag_ros.NodeRecorder(node, recorder, topics)``.
"""

from __future__ import annotations

import datetime
import functools
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from ament_index_python.packages import get_resource, get_resources
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ros2_lite.errors import CliError
from ros2_lite.typenames import normalize_type_name

METADATA_VERSION = 9  # what Jazzy's rosbag2 writes (bags of version 8 are read as well)
# rosbag2 writes the distro it was built for; rosbags would write 'rosbags'.
ROS_DISTRO = os.environ.get('ROS_DISTRO') or 'jazzy'
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration


# ----------------------------------------------------------------------------- type store


def register_workspace_types(
    typestore: Typestore | None = None, packages: Iterable[str] | None = None
) -> Typestore:
    """Add the installed interface packages that rosbags does not know to a type store.

    Every package in the ament index (venv + sourced workspace) is scanned; message types
    missing from the store (help_msgs and other project packages) are parsed from their
    .msg files. Returns the store (a fresh Jazzy store when none is given).
    """
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
    names = sorted(get_resources('rosidl_interfaces')) if packages is None else packages
    missing: dict[str, Any] = {}
    for pkg in names:
        try:
            listing, prefix = get_resource('rosidl_interfaces', pkg)
        except LookupError:
            raise CliError(f"unknown interface package '{pkg}'") from None
        for entry in listing.split():
            if not (entry.startswith('msg/') and entry.endswith('.msg')):
                continue
            type_name = f'{pkg}/msg/{Path(entry).stem}'
            if type_name in store.fielddefs:
                continue
            try:
                text = (Path(prefix) / 'share' / pkg / entry).read_text(encoding='utf-8')
            except OSError:  # listed but not installed (yet): a half-finished rebuild
                continue
            missing.update(get_types_from_msg(text, type_name))
    if missing:
        store.register(missing)
    return store


@functools.cache
def default_typestore() -> Typestore:
    """Process-wide Jazzy store with the workspace types registered (built once)."""
    return register_workspace_types()


# ----------------------------------------------------------------------------- QoS


def to_bag_qos(profile: Any) -> Qos:
    """rosbags Qos from an rclpy QoSProfile (duck-typed) or a Qos (returned as is)."""
    if isinstance(profile, Qos):
        return profile

    def duration(value: Any) -> QosTime:
        nanoseconds = int(getattr(value, 'nanoseconds', 0))
        if nanoseconds >= 2**63 - 1 or nanoseconds < 0:
            return _INFINITE
        return QosTime(*divmod(nanoseconds, 10**9))

    return Qos(
        history=QosHistory[profile.history.name],
        depth=int(profile.depth),
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=duration(profile.deadline),
        lifespan=duration(profile.lifespan),
        liveliness=QosLiveliness[profile.liveliness.name],
        liveliness_lease_duration=duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


# ----------------------------------------------------------------------------- writing


class _McapStorage(McapWriter):
    """rosbags' MCAP writer with rosbag2 Jazzy's file name and channel metadata.

    The file is NAME_0.mcap (the first split, as rosbag2 names it; renamed while open, the
    handle stays valid), channels carry `topic_type_hash` next to `offered_qos_profiles`,
    and the embedded rosbag2 metadata record names the distro.
    """

    def __init__(self, path: Path, compression: Any) -> None:
        super().__init__(path, compression)
        target = path / f'{path.name}_0.mcap'
        os.replace(self.path, target)
        self.path = target

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        metadata = bytearray()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest or '')):
            chunk = _BytesSink()
            write_string(chunk, key)
            write_string(chunk, value)
            metadata += chunk.data
        self.channels.append(Channel(
            connection.id, connection.msgtype, connection.topic,
            connection.ext.serialization_format, bytes(metadata)))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _with_distro(metadata))


class _BytesSink:
    """The write() target rosbags' record helpers need, collecting bytes."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes | memoryview) -> int:
        self.data += data
        return len(data)


def _with_distro(metadata_text: str) -> str:
    """rosbags' metadata YAML text with rosbag2's ros_distro instead of 'rosbags'."""
    return metadata_text.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')


class _Writer(Writer):
    """rosbags' Writer with the MCAP storage above."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapStorage}



class BagRecorder:
    """Write serialized (CDR) messages into a new rosbag2 bag directory.

    A thin, safe layer over rosbags' Writer: topics are added by name, types are resolved
    in the workspace type store, and close() writes metadata.yaml. Use as a context
    manager or call close() yourself; an unclosed bag has no metadata and is unreadable.
    """

    def __init__(
        self, path: str | os.PathLike[str], storage: str = 'mcap',
        typestore: Typestore | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise CliError(f"unknown storage '{storage}' (choose from {', '.join(STORAGES)})")
        self.path = Path(path)
        if self.path.exists():
            raise CliError(f"output folder '{self.path}' already exists")
        self.storage = storage
        self.typestore = typestore if typestore is not None else default_typestore()
        self._writer = _Writer(self.path, version=METADATA_VERSION,
                               storage_plugin=STORAGES[storage])
        # An empty custom_data would be written as null, which Jazzy's yaml-cpp reader rejects.
        self._writer.set_custom_data('recorded_by', 'ros2_lite')
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise CliError(f"cannot create bag '{self.path}': {exc}") from None
        self._connections: dict[str, Any] = {}
        self._closed = False

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> type name of the topics added so far."""
        return {name: conn.msgtype for name, conn in self._connections.items()}

    def has_topic(self, name: str) -> bool:
        """True once add_topic(name, ...) was called."""
        return name in self._connections

    def add_topic(
        self, name: str, type_name: str, offered_qos: Sequence[Any] = (),
        serialization_format: str = 'cdr',
    ) -> None:
        """Declare a topic before its first write; offered_qos: the publishers' profiles."""
        if name in self._connections:
            raise CliError(f"topic '{name}' was already added to the bag")
        msgtype = normalize_type_name(type_name)
        if msgtype not in self.typestore.fielddefs:
            raise CliError(f"type '{msgtype}' of topic '{name}' is not known to the bag type "
                           'store (is its package built and sourced?)')
        self._connections[name] = self._writer.add_connection(
            name, msgtype, typestore=self.typestore,
            serialization_format=serialization_format,
            offered_qos_profiles=[to_bag_qos(p) for p in offered_qos],
        )

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> None:
        """Append one serialized message received (or stamped) at timestamp_ns."""
        connection = self._connections.get(topic)
        if connection is None:
            raise CliError(f"topic '{topic}' was not added to the bag")
        self._writer.write(connection, int(timestamp_ns), bytes(data))

    def message_count(self, topic: str | None = None) -> int:
        """Messages written so far, on one topic or in total."""
        counts = self._writer.counts
        if topic is None:
            return sum(counts.values())
        connection = self._connections.get(topic)
        return counts[connection.id] if connection is not None else 0

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml (idempotent)."""
        if not self._closed:
            self._closed = True
            self._writer.close()
            self._finish_metadata()

    def _finish_metadata(self) -> None:
        """metadata.yaml as rosbag2 Jazzy writes it: the distro, and NAME_0.db3 for sqlite3
        (renamed only now: an open SQLite database must keep its name for its journal)."""
        meta_path = self.path / 'metadata.yaml'
        text = _with_distro(meta_path.read_text(encoding='utf-8'))
        if self.storage == 'sqlite3':
            old, new = f'{self.path.name}.db3', f'{self.path.name}_0.db3'
            if (self.path / old).is_file():
                os.replace(self.path / old, self.path / new)
                text = text.replace(f'- {old}\n', f'- {new}\n').replace(
                    f'path: {old}\n', f'path: {new}\n')
        tmp = meta_path.with_suffix('.yaml.tmp')
        tmp.write_text(text, encoding='utf-8')
        os.replace(tmp, meta_path)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------- reading


@dataclass
class TopicSummary:
    """One topic of a bag as `ros2 bag info` lists it."""

    name: str
    type: str
    count: int
    serialization_format: str = 'cdr'
    offered_qos_profiles: Any = ''
    type_description_hash: str = ''


@dataclass
class BagInfo:
    """What `ros2 bag info` shows, read from metadata.yaml (or the storage file)."""

    path: Path
    files: list[str]
    size_bytes: int
    storage: str
    ros_distro: str
    start_ns: int
    duration_ns: int
    message_count: int
    topics: list[TopicSummary] = field(default_factory=list)
    version: int = 0

    @property
    def end_ns(self) -> int:
        """Timestamp of the last message."""
        return self.start_ns + self.duration_ns

    def counts(self) -> dict[str, int]:
        """Topic name -> message count."""
        return {t.name: t.count for t in self.topics}


def _check_bag(path: str | os.PathLike[str]) -> Path:
    bag_path = Path(path)
    if not bag_path.exists():
        raise CliError(f"bag '{bag_path}' does not exist")
    if bag_path.is_dir() and not (bag_path / 'metadata.yaml').is_file():
        raise CliError(f"'{bag_path}' is not a bag: no metadata.yaml (was recording "
                       'interrupted before the bag was closed?)')
    return bag_path


def read_info(path: str | os.PathLike[str]) -> BagInfo:
    """Summary of a bag directory (or a single .mcap/.db3 file)."""
    bag_path = _check_bag(path)
    if bag_path.is_dir():
        try:
            meta = yaml.safe_load((bag_path / 'metadata.yaml').read_text(encoding='utf-8'))
            info = meta['rosbag2_bagfile_information']
            files = [str(f) for f in info.get('relative_file_paths') or []]
            topics = [
                TopicSummary(
                    name=t['topic_metadata']['name'], type=t['topic_metadata']['type'],
                    count=int(t['message_count']),
                    serialization_format=t['topic_metadata'].get('serialization_format', ''),
                    offered_qos_profiles=t['topic_metadata'].get('offered_qos_profiles', ''),
                    type_description_hash=t['topic_metadata'].get('type_description_hash', ''),
                )
                for t in info.get('topics_with_message_count') or []
            ]
            return BagInfo(
                path=bag_path, files=files,
                size_bytes=sum(f.stat().st_size for f in bag_path.iterdir() if f.is_file()),
                storage=str(info.get('storage_identifier', '')),
                ros_distro=str(info.get('ros_distro') or 'unknown'),
                start_ns=int(info['starting_time']['nanoseconds_since_epoch']),
                duration_ns=int(info['duration']['nanoseconds']),
                message_count=int(info['message_count']), topics=topics,
                version=int(info.get('version', 0)),
            )
        except (yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise CliError(f"cannot read '{bag_path / 'metadata.yaml'}': {exc!r}") from None
    with _ReaderContext(bag_path) as reader:
        counts = {c.topic: 0 for c in reader.connections}
        for conn in reader.connections:
            counts[conn.topic] += conn.msgcount
        topics = [
            TopicSummary(c.topic, c.msgtype, counts[c.topic],
                         getattr(c.ext, 'serialization_format', 'cdr'), '', c.digest)
            for c in reader.connections
        ]
        empty = reader.message_count == 0
        return BagInfo(
            path=bag_path, files=[bag_path.name], size_bytes=bag_path.stat().st_size,
            storage='mcap' if bag_path.suffix == '.mcap' else 'sqlite3',
            ros_distro=reader.ros_distro or 'unknown',
            start_ns=0 if empty else reader.start_time,
            duration_ns=0 if empty else reader.end_time - 1 - reader.start_time,
            message_count=reader.message_count, topics=topics,
        )


class _ReaderContext:
    """Reader context that turns rosbags errors into one-line CliErrors."""

    def __init__(self, path: Path) -> None:
        try:
            self.reader = Reader(path)
        except (ReaderError, FileNotFoundError) as exc:
            raise CliError(f"cannot open bag '{path}': {exc}") from None
        self.path = path

    def __enter__(self) -> Reader:
        try:
            self.reader.open()
        except (ReaderError, OSError) as exc:
            raise CliError(f"cannot open bag '{self.path}': {exc}") from None
        return self.reader

    def __exit__(self, *_exc: object) -> None:
        self.reader.close()


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type name, timestamp ns, CDR bytes) in recording order."""
    wanted = set(topics) if topics is not None else None
    with _ReaderContext(_check_bag(path)) as reader:
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not connections:
            return
        for connection, stamp, data in reader.messages(connections=connections):
            yield connection.topic, connection.msgtype, stamp, data


def topic_qos_profiles(path: str | os.PathLike[str]) -> dict[str, list[Qos]]:
    """Topic -> offered QoS profiles recorded with it (for replaying with matching QoS)."""
    with _ReaderContext(_check_bag(path)) as reader:
        result: dict[str, list[Qos]] = {}
        for conn in reader.connections:
            result.setdefault(conn.topic, []).extend(
                getattr(conn.ext, 'offered_qos_profiles', []) or []
            )
        return result


def deserialize(data: bytes, type_name: str, typestore: Typestore | None = None) -> Any:
    """Decode CDR bytes with rosbags (no rclpy), e.g. to compare bag contents."""
    store = typestore if typestore is not None else default_typestore()
    return store.deserialize_cdr(data, normalize_type_name(type_name))


# ----------------------------------------------------------------------------- formatting


def _format_size(size: int) -> str:
    units = ['B', 'KiB', 'MiB', 'GiB', 'TiB']
    value = float(size)
    index = 0
    while value >= 1024 and index < len(units) - 1:
        value /= 1024
        index += 1
    return f'{value:.0f} {units[index]}' if index == 0 else f'{value:.1f} {units[index]}'


def _seconds(ns: int) -> str:
    """Seconds with all nine fraction digits, as Jazzy's bag info prints them."""
    seconds, fraction = divmod(ns, 10**9)
    return f'{seconds}.{fraction:09d}'


def _time_point(ns: int) -> str:
    stamp = datetime.datetime.fromtimestamp(ns // 10**9)
    return (f"{stamp.strftime('%b')} {stamp.day:2d} {stamp.year} "
            f"{stamp.strftime('%H:%M:%S')}.{ns % 10**9:09d} ({_seconds(ns)})")


def format_topic_names(info: BagInfo) -> str:
    """`ros2 bag info -t`: one topic name a line (service event topics left out)."""
    return ''.join(f'{t.name}\n' for t in info.topics if not _is_service_event(t))


def _is_service_event(topic: TopicSummary) -> bool:
    return topic.name.endswith('/_service_event') and '/srv/' in topic.type


def format_info(info: BagInfo) -> str:
    """The text `ros2 bag info` prints (Jazzy layout: 19-column labels, nanoseconds)."""
    pad = ' ' * 19
    lines = ['', 'Files:             ' + (f'\n{pad}'.join(info.files))]
    lines += [
        f'Bag size:          {_format_size(info.size_bytes)}',
        f'Storage id:        {info.storage}',
        f'ROS Distro:        {info.ros_distro}',
        f'Duration:          {_seconds(info.duration_ns)}s',
        f'Start:             {_time_point(info.start_ns)}',
        f'End:               {_time_point(info.end_ns)}',
        f'Messages:          {info.message_count}',
    ]
    topic_lines = [
        f'Topic: {t.name} | Type: {t.type} | Count: {t.count} | '
        f'Serialization Format: {t.serialization_format}'
        for t in info.topics
    ]
    lines.append('Topic information: ' + (f'\n{pad}'.join(topic_lines)))
    lines += ['Service:           0', 'Service information: ']
    return '\n'.join(lines) + '\n'


# ----------------------------------------------------------------------------- replay


def play(
    path: str | os.PathLike[str], rate: float = 1.0, loop: bool = False, **options: Any
) -> int:
    """Replay a bag on the ROS graph (see ros2_lite.bag_ros.play); returns messages sent."""
    from ros2_lite import bag_ros  # rclpy only when replaying

    return bag_ros.play(path, rate=rate, loop=loop, **options)
