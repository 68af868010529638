"""`ros2 bag record|info|play` on a live graph, and the bag contents read back with rosbags."""

from __future__ import annotations

import re
import signal
import threading
import time
from pathlib import Path

import pytest

from ros2_lite import bag

REQUESTS = '/help/requests'
HERE = Path(__file__).resolve().parent


@pytest.fixture(scope='module')
def recorded(start, ros2, tmp_path_factory) -> dict:
    """Record ~3 s of the stand-in fleet into an MCAP bag, then stop the fleet."""
    fleet = start(helper=True)
    path = tmp_path_factory.mktemp('bags') / 'trial'
    recorder = start('bag', 'record', '-o', str(path), REQUESTS, '/robot1/state', '/chatter')
    assert recorder.wait_for(lambda _l: f"Subscribed to topic '{REQUESTS}'" in recorder.stderr,
                             20), recorder.stderr
    fleet.wait_for(lambda lines: sum('"published"' in x for x in lines) >= 5, 10)
    # record until the fleet has published 20 more messages (not for a fixed time)
    base = sum('published' in r for r in fleet.records())
    assert fleet.wait_for(lambda lines: sum('"published"' in x for x in lines) >= base + 20, 30)
    rc = recorder.stop(signal.SIGINT)
    fleet.stop(signal.SIGINT)
    published = [r['attempt'] for r in fleet.records() if 'published' in r]
    return {'path': path, 'rc': rc, 'published': published, 'recorder': recorder}


def test_record_writes_a_closed_bag(recorded) -> None:
    assert recorded['rc'] == 0, recorded['recorder'].stderr
    assert 'Traceback' not in recorded['recorder'].stderr
    path: Path = recorded['path']
    assert (path / 'metadata.yaml').is_file() and any(path.glob('*.mcap'))


def test_bag_info_counts_match_contents(ros2, recorded) -> None:
    path = recorded['path']
    result = ros2('bag', 'info', str(path))
    assert result.returncode == 0, result.stderr
    counted = {}
    for topic, _type, _stamp, _data in bag.iter_messages(path):
        counted[topic] = counted.get(topic, 0) + 1
    for topic, count in counted.items():
        assert re.search(rf'Topic: {re.escape(topic)} \| Type: \S+ \| Count: {count} \|',
                         result.stdout), result.stdout
    assert f'Messages:          {sum(counted.values())}\n' in result.stdout
    assert 'Storage id:        mcap' in result.stdout
    assert counted['/robot1/state'] == 1  # the latched message, thanks to transient local
    assert counted[REQUESTS] >= 15  # ~3 s at 10 Hz


def test_recorded_requests_equal_what_was_published(recorded, expected_request) -> None:
    messages = [bag.deserialize(data, type_name) for _t, type_name, _s, data
                in bag.iter_messages(recorded['path'], [REQUESTS])]
    attempts = [m.attempt for m in messages]
    assert attempts == list(range(attempts[0], attempts[0] + len(attempts)))  # nothing lost
    assert set(attempts) <= set(recorded['published'])
    for msg in messages:
        want = expected_request(msg.attempt)
        assert msg.request_id == want['request_id'] and msg.description == want['description']
        assert (msg.conflict_cell.x, msg.conflict_cell.y) == (
            want['conflict_cell']['x'], want['conflict_cell']['y'])
        assert list(msg.required_capabilities) == want['required_capabilities']
        assert msg.bidding_window == want['bidding_window'] and msg.header.frame_id == 'map'
    stamps = [s for _t, _ty, s, _d in bag.iter_messages(recorded['path'], [REQUESTS])]
    gaps = [(b - a) / 1e9 for a, b in zip(stamps, stamps[1:], strict=False)]
    assert 0.05 < sum(gaps) / len(gaps) < 0.2  # receive times keep the 10 Hz spacing


def test_play_republishes_the_recording(start, ros2, recorded) -> None:
    listener = start('--no-publish', '--listen-requests', helper=True)
    path = recorded['path']
    info = bag.read_info(path)
    recorded_attempts = [bag.deserialize(d, ty).attempt
                         for _t, ty, _s, d in bag.iter_messages(path, [REQUESTS])]
    began = time.monotonic()
    result = ros2('bag', 'play', str(path), timeout=60)
    took = time.monotonic() - began
    assert result.returncode == 0, result.stderr
    assert listener.wait_for(
        lambda lines: sum(REQUESTS in x for x in lines) >= len(recorded_attempts), 10)
    heard = [r['attempt'] for r in listener.records() if r.get('topic') == REQUESTS]
    assert heard == recorded_attempts
    assert took >= info.duration_ns / 1e9  # recorded timing, not a burst
    fast = ros2('bag', 'play', str(path), '--rate', '4', '--topics', REQUESTS, timeout=60)
    assert fast.returncode == 0, fast.stderr
    assert listener.wait_for(
        lambda lines: sum(REQUESTS in x for x in lines) >= 2 * len(recorded_attempts), 10)
    listener.stop()


def test_record_all_to_sqlite3_and_stop_with_sigterm(start, ros2, tmp_path) -> None:
    fleet = start('--rate', '20', helper=True)
    path = tmp_path / 'all'
    recorder = start('bag', 'record', '-a', '-s', 'sqlite3', '-o', str(path))
    assert recorder.wait_for(lambda _l: f"Subscribed to topic '{REQUESTS}'" in recorder.stderr,
                             20), recorder.stderr
    # record until the fleet has published 15 more requests (not for a fixed time)
    base = sum('published' in r for r in fleet.records())
    assert fleet.wait_for(lambda lines: sum('"published"' in x for x in lines) >= base + 15, 30)
    assert recorder.stop(signal.SIGTERM) == 0, recorder.stderr
    fleet.stop()
    info = bag.read_info(path)
    assert info.storage == 'sqlite3' and any(path.glob('*.db3'))
    counts = info.counts()
    assert counts[REQUESTS] >= 10 and '/chatter' in counts and '/robot1/state' in counts
    result = ros2('bag', 'info', str(path))
    assert 'Storage id:        sqlite3' in result.stdout


def test_library_api_records_and_replays_in_process(ros_env, tmp_path) -> None:
    """What the trial runner does: record own topics in-process, then bag.play onto them."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from help_msgs.msg import HelpAck
    from ros2_lite.bag_ros import NodeRecorder

    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('trial_runner_test', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        publisher = node.create_publisher(HelpAck, '/robot2/help/acks', 10)
        recorder = bag.BagRecorder(tmp_path / 'acks')
        watcher = NodeRecorder(node, recorder, ['/robot2/help/acks'])
        assert watcher.matched_publishers('/robot2/help/acks') == 0     # not recorded yet
        node.create_timer(0.1, watcher.poll)
        sent = 0

        def send() -> None:
            nonlocal sent
            # the first ack only once the bag's reader is matched with this writer
            if watcher.matched_publishers('/robot2/help/acks') >= 1 and sent < 8:
                publisher.publish(HelpAck(request_id='r1', sequence=sent, result=1))
                sent += 1

        node.create_timer(0.05, send)
        end = time.monotonic() + 20
        while recorder.message_count() < 8 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert watcher.matched_publishers('/robot2/help/acks') == 1
        watcher.stop()
        assert watcher.matched_publishers('/robot2/help/acks') == 0
        recorder.close()
        got = [bag.deserialize(d, ty).sequence for _t, ty, _s, d in
               bag.iter_messages(tmp_path / 'acks')]
        assert got == list(range(8))

        heard: list[int] = []
        node.create_subscription(HelpAck, '/robot2/help/acks',
                                 lambda m: heard.append(m.sequence), 10)
        def spin_until_heard() -> None:
            end = time.monotonic() + 20
            while len(heard) < 8 and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)

        spinner = threading.Thread(target=spin_until_heard)
        spinner.start()
        assert bag.play(tmp_path / 'acks', rate=2.0, wait_for_subscribers=5.0,
                        domain_id=int(ros_env['ROS_DOMAIN_ID'])) == 8
        spinner.join(15)
        assert heard == list(range(8))
    finally:
        rclpy.try_shutdown(context=context)


def _write_bag(path: Path) -> None:
    """4 requests on /old/requests (100 ms apart) and one conflict among them."""
    from rclpy.serialization import serialize_message

    from help_msgs.msg import Conflict, HelpRequest

    start = 1_700_000_000 * 10**9
    with bag.BagRecorder(path) as recorder:
        recorder.add_topic('/old/requests', 'help_msgs/msg/HelpRequest')
        recorder.add_topic('/robot1/conflicts', 'help_msgs/msg/Conflict')
        for i in range(4):
            msg = HelpRequest(request_id=f'replayed-{i}', attempt=i)
            recorder.write('/old/requests', serialize_message(msg), start + i * 10**8)
        recorder.write('/robot1/conflicts', serialize_message(Conflict(conflict_id='nope')),
                       start + 5 * 10**7)


def _replayed(listener) -> list[str]:
    return [r['request_id'] for r in listener.records()
            if str(r.get('request_id', '')).startswith('replayed-')]


def test_play_paused_remapped_and_filtered(start, ros2, ros_env, tmp_path) -> None:
    """--start-paused until the resume service, --remap and --exclude-topics in one replay."""
    path = tmp_path / 'remap'
    _write_bag(path)
    listener = start('--no-publish', '--listen-requests', helper=True)
    # Announcing often, the player's services are found at once by the service calls.
    fast = dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(HERE / 'fastdds_fast_announce.xml'))
    player = start('bag', 'play', str(path), '--start-paused', '--remap',
                   'old/requests:=/help/requests', '--exclude-topics', '/robot1/conflicts',
                   '--disable-keyboard-controls', env=fast)
    assert player.wait_for(lambda _l: 'Paused' in player.stderr, 20), player.stderr
    assert 'deprecated' not in player.stderr  # the rule is play's own, not a global rcl remap
    state = ros2('service', 'call', '/rosbag2_player/is_paused', 'std_srvs/srv/Trigger')
    assert "success=True, message='paused'" in state.stdout, state.stderr
    assert _replayed(listener) == []  # the whole bag (0.3 s) would be over by now
    resumed = ros2('service', 'call', '/rosbag2_player/resume', 'std_srvs/srv/Empty')
    assert resumed.returncode == 0, resumed.stderr
    assert listener.wait_for(lambda _lines: len(_replayed(listener)) >= 4, 15)
    assert player.proc.wait(15) == 0
    assert 'Playback finished: 4 messages' in player.stderr
    assert _replayed(listener) == [f'replayed-{i}' for i in range(4)]
    # The conflict was due between the first two requests; excluded, it never came.
    assert not any(r.get('topic') == '/robot1/conflicts' for r in listener.records())
    listener.stop()


def test_record_all_subscribes_to_known_topics_before_discovery(start, ros_env,
                                                                tmp_path) -> None:
    """`bag record -a --known-topics FILE`: the protocol topic is read before any publisher
    exists, so the first offers of a trial (volatile, sent once) end up in the bag."""
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor

    from help_msgs.msg import HelpOffer

    offers = '/mobile_1/help/offers'
    known = tmp_path / 'known_topics.txt'
    known.write_text(f'# fleet protocol topics\n{offers} help_msgs/msg/HelpOffer\n'
                     '/mobile_1/help/acks help_msgs/msg/NoSuchType\n')
    path = tmp_path / 'early'
    recorder = start('bag', 'record', '-a', '--known-topics', str(known), '-o', str(path))
    assert recorder.wait_for(
        lambda _l: f"Subscribed to topic '{offers}' (known topic" in recorder.stderr
        and "Not recording topic '/mobile_1/help/acks'" in recorder.stderr,  # unknown type
        20), recorder.stderr
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('offer_sender', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def spin_until(done, timeout: float) -> bool:
            end = time.monotonic() + timeout
            while not done() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            return done()

        # the bag's reader is on the graph while the topic has no writer at all
        assert spin_until(lambda: node.count_subscribers(offers) >= 1, 20)
        assert node.count_publishers(offers) == 0
        publisher = node.create_publisher(HelpOffer, offers, 10)
        assert spin_until(lambda: publisher.get_subscription_count() >= 1, 20)
        for i in range(4):
            publisher.publish(HelpOffer(request_id='r1', helper_id=f'forklift_{i}'))
        assert publisher.wait_for_all_acked(Duration(seconds=10))
    finally:
        rclpy.try_shutdown(context=context)
    assert recorder.stop(signal.SIGINT) == 0, recorder.stderr
    info = bag.read_info(path)
    assert info.counts().get(offers) == 4
    assert next(t.type for t in info.topics if t.name == offers) == 'help_msgs/msg/HelpOffer'
    got = [bag.deserialize(d, ty).helper_id for t, ty, _s, d in bag.iter_messages(path)
           if t == offers]
    assert got == [f'forklift_{i}' for i in range(4)]
