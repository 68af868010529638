"""Bags as rosbag2 Jazzy writes them, checked without rosbags: a minimal MCAP reader of
this file (the `mcap` package is not installed) decodes what BagRecorder wrote; old bags
(version 8, NAME.mcap, written by plain rosbags) still read; `param load` files apply
their '/**' section by default (Jazzy). No second ROS process needed.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from rclpy.serialization import deserialize_message, serialize_message

from help_msgs.msg import GridCell, HelpRequest
from ros2_lite import bag
from ros2_lite.errors import CliError
from ros2_lite.param import parameters_from_file

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_METADATA = 0x0C


@dataclass
class McapContent:
    """What a bag test needs from an MCAP file, read record by record (spec v0)."""

    profile: str = ''
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


class _Cursor:
    """Little-endian reads over bytes, as the MCAP specification lays records out."""

    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, size: int) -> bytes:
        assert self.pos + size <= len(self.data), 'record runs past its end'
        chunk = self.data[self.pos:self.pos + size]
        self.pos += size
        return chunk

    def u16(self) -> int:
        return struct.unpack('<H', self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack('<I', self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack('<Q', self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode('utf-8')

    def string_map(self) -> dict[str, str]:
        end = self.u32() + self.pos
        result = {}
        while self.pos < end:
            key = self.string()
            result[key] = self.string()
        return result

    def done(self) -> bool:
        return self.pos >= len(self.data)


def read_mcap(path: Path) -> McapContent:
    """Schemas, channels, messages (in chunks or not) and metadata records of a file."""
    data = path.read_bytes()
    assert data.startswith(MAGIC) and data.endswith(MAGIC), 'not an MCAP file'
    content = McapContent()
    _read_records(_Cursor(data[len(MAGIC):-len(MAGIC)]), content)
    return content


def _read_records(cursor: _Cursor, content: McapContent) -> None:
    while not cursor.done():
        opcode = cursor.take(1)[0]
        record = _Cursor(cursor.take(cursor.u64()))
        if opcode == OP_HEADER:
            content.profile = record.string()
        elif opcode == OP_SCHEMA:
            schema_id, name, encoding = record.u16(), record.string(), record.string()
            content.schemas[schema_id] = (name, encoding, record.take(record.u32()))
        elif opcode == OP_CHANNEL:
            channel_id, schema_id = record.u16(), record.u16()
            topic, encoding = record.string(), record.string()
            content.channels[channel_id] = (schema_id, topic, encoding, record.string_map())
        elif opcode == OP_MESSAGE:
            channel_id, _sequence, log_time, _publish_time = (
                record.u16(), record.u32(), record.u64(), record.u64())
            content.messages.append((channel_id, log_time, record.data[record.pos:]))
        elif opcode == OP_CHUNK:
            record.u64(), record.u64(), record.u64(), record.u32()
            assert record.string() == '', 'compressed chunk (the recorder writes none)'
            _read_records(_Cursor(record.take(record.u64())), content)
        elif opcode == OP_METADATA:
            name = record.string()
            content.metadata[name] = record.string_map()
        elif opcode == OP_FOOTER:
            return


def _expected_hash(type_name: str) -> str:
    """RIHS01 hash that rosidl generated for the installed help_msgs type."""
    package, _, name = type_name.split('/')
    share = Path(get_package_share_directory(package))
    generated = json.loads((share / 'msg' / f'{name}.json').read_text())
    return next(h['hash_string'] for h in generated['type_hashes']
                if h['type_name'] == type_name)


def test_recorded_mcap_decodes_with_an_independent_reader(tmp_path: Path) -> None:
    path = tmp_path / 'trial'
    start = 1_700_000_000 * 10**9
    sent = []
    with bag.BagRecorder(path, storage='mcap') as recorder:
        recorder.add_topic('/mobile_1/help/offers', 'help_msgs/msg/HelpRequest')
        for i in range(4):
            msg = HelpRequest(request_id=f'r{i}', attempt=i, description='pallet in aisle 3')
            msg.conflict_cell = GridCell(x=i, y=7)
            recorder.write('/mobile_1/help/offers', serialize_message(msg), start + i * 1000)
            sent.append(msg)
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'trial_0.mcap']
    content = read_mcap(path / 'trial_0.mcap')
    assert content.profile == 'ros2'
    (schema_id, topic, encoding, channel_meta), = content.channels.values()
    assert topic == '/mobile_1/help/offers' and encoding == 'cdr'
    name, schema_encoding, definition = content.schemas[schema_id]
    assert name == 'help_msgs/msg/HelpRequest' and schema_encoding == 'ros2msg'
    assert b'request_id' in definition
    assert channel_meta['topic_type_hash'] == _expected_hash('help_msgs/msg/HelpRequest')
    assert 'offered_qos_profiles' in channel_meta
    assert [stamp for _, stamp, _ in content.messages] == [start + i * 1000 for i in range(4)]
    got = [deserialize_message(data, HelpRequest) for _, _, data in content.messages]
    assert [(m.request_id, m.attempt, m.conflict_cell.x) for m in got] == [
        (m.request_id, m.attempt, m.conflict_cell.x) for m in sent]
    embedded = yaml.safe_load(content.metadata['rosbag2']['serialized_metadata'])
    assert embedded['ros_distro'] == 'jazzy' and embedded['version'] == 9
    assert embedded['relative_file_paths'] == ['trial_0.mcap']
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy' and meta['version'] == 9
    assert meta['relative_file_paths'] == ['trial_0.mcap']
    assert [f['path'] for f in meta['files']] == ['trial_0.mcap']
    text = bag.format_info(bag.read_info(path))
    assert 'ROS Distro:        jazzy\n' in text and 'Files:             trial_0.mcap\n' in text


def test_sqlite3_bag_is_named_like_rosbag2(tmp_path: Path) -> None:
    path = tmp_path / 'run'
    with bag.BagRecorder(path, storage='sqlite3') as recorder:
        recorder.add_topic('/a', 'help_msgs/msg/HelpRequest')
        recorder.write('/a', serialize_message(HelpRequest(request_id='x')), 5)
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'run_0.db3']
    info = bag.read_info(path)
    assert info.files == ['run_0.db3'] and info.ros_distro == 'jazzy' and info.version == 9
    (_, _, _, data), = bag.iter_messages(path)
    assert deserialize_message(data, HelpRequest).request_id == 'x'


def test_version_8_bags_of_plain_rosbags_still_read(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / 'old'
    writer = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connection = writer.add_connection('/help/requests', 'help_msgs/msg/HelpRequest',
                                       typestore=bag.default_typestore())
    writer.write(connection, 42, serialize_message(HelpRequest(request_id='old')))
    writer.close()
    assert (path / 'old.mcap').is_file()
    info = bag.read_info(path)
    assert info.version == 8 and info.files == ['old.mcap'] and info.counts() == {
        '/help/requests': 1}
    (_, type_name, stamp, data), = bag.iter_messages(path)
    assert type_name == 'help_msgs/msg/HelpRequest' and stamp == 42
    assert deserialize_message(data, HelpRequest).request_id == 'old'
    assert bag.topic_qos_profiles(path) == {'/help/requests': []}


def test_param_file_wildcard_applies_by_default(tmp_path: Path) -> None:
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'max_speed': 0.5, 'capacity': 1}},
        '/robot1/fleet': {'ros__parameters': {'capacity': 7}},
    }))
    values = {p.name: p for p in parameters_from_file(str(path), '/robot1/fleet')}
    assert set(values) == {'max_speed', 'capacity'}
    assert values['capacity'].value.integer_value == 7  # the node's own entry wins
    only_own = parameters_from_file(str(path), '/robot1/fleet', use_wildcard=False)
    assert [p.name for p in only_own] == ['capacity']
    wildcard_only = parameters_from_file(str(path), '/other')
    assert sorted(p.name for p in wildcard_only) == ['capacity', 'max_speed']
    with pytest.raises(CliError, match='does not contain parameters for /other'):
        parameters_from_file(str(path), '/other', use_wildcard=False)


def test_param_load_cli_offers_no_use_wildcard(ros2) -> None:
    result = ros2('param', 'load', '-h')
    assert result.returncode == 0
    assert '--no-use-wildcard' in result.stdout and '--use-wildcard' in result.stdout


def test_known_topics_file_lines(tmp_path: Path) -> None:
    from ros2_lite.bag_ros import read_known_topics

    path = tmp_path / 'known.txt'
    path.write_text('# protocol\nhelp/requests help_msgs/msg/HelpRequest\n\n'
                    '/mobile_1/help/offers help_msgs/msg/HelpOffer  # offers\n')
    assert read_known_topics(path) == {'/help/requests': 'help_msgs/msg/HelpRequest',
                                       '/mobile_1/help/offers': 'help_msgs/msg/HelpOffer'}
    path.write_text('/help/requests\n')
    with pytest.raises(CliError, match="line 1: expected 'TOPIC TYPE'"):
        read_known_topics(path)
    with pytest.raises(CliError, match='cannot read known-topics file'):
        read_known_topics(tmp_path / 'missing.txt')
