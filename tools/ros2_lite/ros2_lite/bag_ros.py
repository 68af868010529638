"""Live side of bags: record topics from the graph, replay a bag onto it (rclpy).

Recording uses raw subscriptions, so the CDR bytes go to the bag untouched; replay
publishes those bytes again (rclpy's ``Publisher.publish`` accepts ``bytes``), keeping the
recorded spacing of messages divided by the rate. Both adapt QoS to the publishers
that were (or are) there, like rosbag2: reliable/transient-local only when all offered it.

    from ros2_lite.bag import BagRecorder
    from ros2_lite.bag_ros import NodeRecorder, play

    rec = BagRecorder('trial_01')                       # inside an rclpy program
    watcher = NodeRecorder(node, rec, ['/help/requests', '/robot1/state'])
    node.create_timer(0.2, watcher.poll)                # subscribes as topics appear
    ...
    watcher.stop(); rec.close()

    play('trial_01', rate=2.0)                          # returns the number of messages sent
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ros2_lite.bag import BagRecorder, iter_messages, read_info, topic_qos_profiles
from ros2_lite.errors import CliError
from ros2_lite.session import Session, expand_name, is_hidden
from ros2_lite.typenames import load_interface

RECORD_DEPTH = 100  # generous queue: a recorder should not drop bursts
DRAIN_STEPS = 50  # callbacks taken after a stop request before the bag is closed
Logger = Callable[[str], None]


def _recording_qos(offers: list[Any]) -> QoSProfile:
    reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _early_qos() -> QoSProfile:
    """QoS of a subscription made before its publishers are known: reliable and volatile
    match the fleet's protocol writers (reliable, volatile or transient local)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def read_known_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """A known-topics file: one 'TOPIC TYPE' a line ('#' starts a comment), e.g.
    '/mobile_1/help/offers help_msgs/msg/HelpOffer'. Bad lines are a CliError."""
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise CliError(f"cannot read known-topics file '{path}': {exc.strerror}") from None
    topics: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split('#', 1)[0].split()
        if not words:
            continue
        if len(words) != 2:
            raise CliError(f"known-topics file '{path}' line {number}: expected "
                           f"'TOPIC TYPE', got '{line.strip()}'")
        topics[expand_name(words[0])] = words[1]
    return topics


class NodeRecorder:
    """Subscribe (raw) to topics of a node's graph and write what arrives into a BagRecorder.

    topics: exact names to record; all_topics: everything visible (hidden ones only with
    include_hidden); regex/exclude: patterns on the topic name. Call poll() periodically:
    it subscribes to wanted topics once they have a publisher (so their QoS can be matched).
    known_topics (topic -> type): wanted ones are subscribed at once, before discovery, so
    their first (volatile) messages are not lost (see _subscribe_early).
    """

    def __init__(
        self, node: Node, recorder: BagRecorder, topics: Iterable[str] = (),
        all_topics: bool = False, regex: str | None = None, exclude: str | None = None,
        include_hidden: bool = False, stamp_ns: Callable[[], int] = time.time_ns,
        log: Logger | None = None, known_topics: Mapping[str, str] | None = None,
    ) -> None:
        self.node = node
        self.recorder = recorder
        self.topics = {t if t.startswith('/') else f'/{t}' for t in topics}
        self.all_topics = all_topics
        try:
            self.regex = re.compile(regex) if regex else None
            self.exclude = re.compile(exclude) if exclude else None
        except re.error as exc:
            raise CliError(f'invalid regular expression: {exc}') from None
        self.include_hidden = include_hidden
        self.stamp_ns = stamp_ns
        self.log = log or (lambda text: node.get_logger().info(text))
        self._subscriptions: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._stopped = False
        # Topics subscribed before discovery (reliable, volatile), by their known type.
        self._early: dict[str, str] = {}
        self._unchecked: set[str] = set()  # early ones whose publishers' QoS is not seen yet
        for topic, type_name in (known_topics or {}).items():
            self._subscribe_early(expand_name(topic), type_name)

    def wanted(self, topic: str) -> bool:
        """Whether topic matches the selection."""
        if self.exclude is not None and self.exclude.search(topic):
            return False
        if topic in self.topics:
            return True
        if is_hidden(topic) and not self.include_hidden:
            return False
        return self.all_topics or bool(self.regex and self.regex.search(topic))

    @property
    def subscribed(self) -> list[str]:
        """Topics being recorded."""
        return sorted(self._subscriptions)

    def matched_publishers(self, topic: str) -> int:
        """Writers the bag's reader of ``topic`` is matched with (0 while it is not recorded)."""
        subscription = self._subscriptions.get(topic)
        return subscription.get_publisher_count() if subscription is not None else 0

    def _subscribe_early(self, topic: str, type_name: str) -> None:
        """Subscribe now, before any publisher is seen, so that no early volatile message of
        a known topic is lost; the topic enters the bag with its first message (and the
        publishers' QoS seen then)."""
        if topic in self._subscriptions or not self.wanted(topic):
            return
        try:
            msg_class = load_interface(type_name)
        except CliError as exc:
            self._skip(topic, str(exc))
            return
        self._early[topic] = type_name
        self._unchecked.add(topic)
        self._subscriptions[topic] = self.node.create_subscription(
            msg_class, topic, self._writer_for(topic), _early_qos(), raw=True)
        self.log(f"Subscribed to topic '{topic}' (known topic, before discovery)")

    def _adapt_early(self, topic: str) -> None:
        """Replace an early reliable subscription that a best-effort publisher cannot serve
        (reliable readers do not match best-effort writers) by one adapted to the offers."""
        offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
        if not offers:
            return
        self._unchecked.discard(topic)
        if not any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offers):
            return
        msg_class = load_interface(self._early[topic])
        self.node.destroy_subscription(self._subscriptions.pop(topic))
        self._subscriptions[topic] = self.node.create_subscription(
            msg_class, topic, self._writer_for(topic), _recording_qos(offers), raw=True)
        self.log(f"Resubscribed to topic '{topic}' with the publishers' QoS (best effort)")

    def poll(self) -> None:
        """Subscribe to newly discovered wanted topics (nothing after stop())."""
        if self._stopped:
            return
        for topic in list(self._unchecked):
            self._adapt_early(topic)
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._subscriptions or topic in self._skipped or not self.wanted(topic):
                continue
            offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if not offers:
                continue
            if len(types) != 1:
                self._skip(topic, f'it has several types ({", ".join(types)})')
                continue
            try:
                msg_class = load_interface(types[0])
                if not self.recorder.has_topic(topic):
                    self.recorder.add_topic(topic, types[0], offered_qos=offers)
            except CliError as exc:
                self._skip(topic, str(exc))
                continue
            self._subscriptions[topic] = self.node.create_subscription(
                msg_class, topic, self._writer_for(topic), _recording_qos(offers), raw=True)
            self.log(f"Subscribed to topic '{topic}'")

    def _writer_for(self, topic: str) -> Callable[[bytes], None]:
        def write(data: bytes) -> None:
            if self._stopped:
                return
            if not self.recorder.has_topic(topic):  # an early (known-topic) subscription
                offers = [i.qos_profile
                          for i in self.node.get_publishers_info_by_topic(topic)]
                try:
                    self.recorder.add_topic(topic, self._early.get(topic, ''), offers)
                except CliError as exc:
                    self._stop_topic(topic, str(exc))
                    return
            self.recorder.write(topic, data, self.stamp_ns())
        return write

    def _stop_topic(self, topic: str, why: str) -> None:
        subscription = self._subscriptions.pop(topic, None)
        self._unchecked.discard(topic)
        if subscription is not None:
            self.node.destroy_subscription(subscription)
        self._skip(topic, why)

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.node.get_logger().warning(f"Not recording topic '{topic}': {why}")

    def stop(self) -> None:
        """Stop recording for good: destroy the subscriptions (call before closing the bag)."""
        self._stopped = True
        for subscription in self._subscriptions.values():
            self.node.destroy_subscription(subscription)
        self._subscriptions.clear()


def record(
    path: str | os.PathLike[str], topics: Iterable[str] = (), storage: str = 'mcap',
    all_topics: bool = False, regex: str | None = None, exclude: str | None = None,
    include_hidden: bool = False, polling_interval: float = 0.1,
    session: Session | None = None, duration: float | None = None,
    domain_id: int | None = None, known_topics: Mapping[str, str] | None = None,
) -> dict[str, int]:
    """Record until a stop is requested (Ctrl-C) or duration seconds; returns counts.

    The bag is closed (metadata written) on every way out, errors included.
    """
    topics = list(topics)
    if not (topics or all_topics or regex):
        raise CliError('no topics to record: name topics, or use -a/--all or -e REGEX')
    for pattern in (regex, exclude):
        try:
            re.compile(pattern or '')
        except re.error as exc:
            raise CliError(f"invalid regular expression '{pattern}': {exc}") from None
    sess = session or Session('rosbag2_recorder', hidden=False, enable_rosout=True,
                              handle_signals=False, domain_id=domain_id)
    try:
        with BagRecorder(path, storage=storage) as recorder:
            return _record_loop(sess, recorder, NodeRecorder(
                sess.node, recorder, topics, all_topics, regex, exclude, include_hidden,
                known_topics=known_topics), polling_interval, duration)
    finally:
        if session is None:
            sess.close()


def _record_loop(sess: Session, recorder: BagRecorder, watcher: NodeRecorder,
                 polling_interval: float, duration: float | None) -> dict[str, int]:
    logger = sess.node.get_logger()
    try:
        logger.info('Listening for topics...')
        end = None if duration is None else time.monotonic() + duration
        announced = False
        while not sess.stop_requested and (end is None or time.monotonic() < end):
            watcher.poll()
            if not announced:
                logger.info('Recording...')
                announced = True
            sess.spin_for(polling_interval)
        # messages already received (a reliable writer saw them acknowledged) are written
        # too: take what is ready without waiting, a bounded number of times
        for _ in range(DRAIN_STEPS):
            sess.executor.spin_once(timeout_sec=0.0)
    finally:
        watcher.stop()  # no callback may write once the bag is being closed
    counts = {name: recorder.message_count(name) for name in recorder.topics}
    logger.info(f'Recording stopped: {sum(counts.values())} messages on '
                f'{len(counts)} topics written to {recorder.path}')
    return counts


def playback_qos(offers: list[Any]) -> QoSProfile:
    """Publisher QoS from the recorded offers (rosbags Qos): the common policy, else weaker."""
    reliable = not offers or all(q.reliability.name == 'RELIABLE' for q in offers)
    latched = bool(offers) and all(q.durability.name == 'TRANSIENT_LOCAL' for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def parse_remaps(rules: Iterable[str]) -> dict[str, str]:
    """`--remap from:=to` rules as {'/from': '/to'} (relative names live under '/')."""
    remaps: dict[str, str] = {}
    for rule in rules:
        source, sep, target = rule.partition(':=')
        if not sep or not source.strip() or not target.strip():
            raise CliError(f"invalid remap rule '{rule}': expected 'old_topic:=new_topic'")
        if ':' in source:
            raise CliError(f"remap rule '{rule}': node-specific rules (node:from:=to) are not "
                           'supported')
        remaps[expand_name(source)] = expand_name(target)
    return remaps


def select_topics(
    names: Iterable[str], topics: Iterable[str] | None = None, regex: str | None = None,
    exclude_regex: str | None = None, exclude_topics: Iterable[str] = (),
) -> list[str]:
    """The bag topics a replay publishes, with rosbag2's rules.

    topics and regex select (either one is enough; neither: every topic); exclude_topics
    and exclude_regex then drop topics again.
    """
    try:
        pattern = re.compile(regex) if regex else None
        excluded = re.compile(exclude_regex) if exclude_regex else None
    except re.error as exc:
        raise CliError(f'invalid regular expression: {exc}') from None
    wanted = None if topics is None else {expand_name(t) for t in topics}
    dropped = {expand_name(t) for t in exclude_topics}
    chosen = []
    for name in names:
        picked = (wanted is None and pattern is None) or (
            (wanted is not None and name in wanted)
            or (pattern is not None and pattern.search(name) is not None))
        if picked and name not in dropped and not (excluded and excluded.search(name)):
            chosen.append(name)
    return chosen


def play(
    path: str | os.PathLike[str], rate: float = 1.0, loop: bool = False,
    topics: Iterable[str] | None = None, start_offset: float = 0.0, delay: float = 0.0,
    clock_hz: float = 0.0, wait_for_subscribers: float = 4.0, node: Node | None = None,
    should_stop: Callable[[], bool] | None = None, log: Logger | None = None,
    domain_id: int | None = None, regex: str | None = None,
    exclude_regex: str | None = None, exclude_topics: Iterable[str] = (),
    remap: dict[str, str] | None = None, start_paused: bool = False,
    spin: Callable[[float], None] | None = None, controls: bool | None = None,
    keyboard: bool = False, min_subscribers: int = 0,
) -> int:
    """Publish a bag's messages with their recorded spacing / rate; returns messages sent.

    node: publish from this node (else a private 'rosbag2_player' node is created);
    wait_for_subscribers: at most this many seconds before the first message for
    subscribers to match (discovery can take seconds; messages sent before a volatile
    subscriber matched are lost); play starts earlier once matches stop changing, or, with
    min_subscribers > 0, once every topic has that many matched subscribers.
    clock_hz > 0 also publishes the bag time on /clock. domain_id: ROS domain of the
    private node (default: ROS_DOMAIN_ID). topics/regex/exclude_*: see select_topics;
    remap: {'/bag/topic': '/published/as'}.
    start_paused: wait for a resume before the first message. controls (default: only
    for the private node) offers std_srvs services `~/pause`, `~/resume`,
    `~/toggle_paused` (Empty) and `~/is_paused` (Trigger, success = paused) on the player
    node; they are answered while play spins: spin(seconds) runs the node's callbacks
    (the private node's executor when node is None; pass one for a node of your own, else
    nobody answers). keyboard: space toggles pause when stdin is the terminal.
    """
    if not rate > 0:
        raise CliError(f'--rate must be > 0, got {rate}')
    if start_offset < 0 or delay < 0:
        raise CliError('--start-offset and --delay must be >= 0')
    if min_subscribers < 0:
        raise CliError(f'--min-subscribers must be >= 0, got {min_subscribers}')
    info = read_info(path)
    offers = topic_qos_profiles(path)
    chosen = set(select_topics([t.name for t in info.topics], topics, regex, exclude_regex,
                               exclude_topics))
    remap = remap or {}
    session = None if node is not None else Session(
        'rosbag2_player', hidden=False, enable_rosout=True, handle_signals=False,
        domain_id=domain_id)
    player = node if node is not None else session.node
    if spin is None and session is not None:
        spin = session.spin_once
    say = log or (lambda text: player.get_logger().info(text))
    stop = should_stop or (lambda: False)
    publishers: dict[str, Any] = {}
    clock: _BagClock | None = None
    control = _PlaybackControl(player, start_paused,
                               services=session is not None if controls is None else controls,
                               keyboard=keyboard)
    sent = 0
    try:
        for summary in info.topics:
            if summary.name not in chosen:
                continue
            try:
                msg_class = load_interface(summary.type)
            except CliError as exc:
                player.get_logger().warning(f"Not playing topic '{summary.name}': {exc}")
                continue
            publishers[summary.name] = player.create_publisher(
                msg_class, remap.get(summary.name, summary.name),
                playback_qos(offers.get(summary.name, [])))
        if clock_hz > 0:
            clock = _BagClock(player, clock_hz, rate)
        if not publishers or info.message_count == 0:
            say('Nothing to play')
            return 0
        say(f"Playing '{info.path}' at rate {rate:g}: {len(publishers)} topics")
        timeline = _Timeline(rate, stop, clock, control, spin)
        _await_subscribers(list(publishers.values()), wait_for_subscribers, stop,
                           timeline.idle, min_subscribers)
        if control.paused:
            say('Paused: resume with the space key or '
                f"'ros2 service call {player.get_fully_qualified_name()}/resume "
                "std_srvs/srv/Empty'")
        start_ns = info.start_ns + int(start_offset * 1e9)
        while not stop():
            timeline.restart(time.monotonic() + delay, start_ns)
            for topic, _type, stamp, data in iter_messages(path, publishers):
                if stamp < start_ns:
                    continue
                if not timeline.wait_for(stamp):
                    break
                publishers[topic].publish(bytes(data))
                sent += 1
            if not loop:
                break
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=1.0))
        say(f'Playback finished: {sent} messages')
        return sent
    finally:
        control.close()
        for publisher in publishers.values():
            player.destroy_publisher(publisher)
        if clock is not None:
            player.destroy_publisher(clock.publisher)
        if session is not None:
            session.close()


SETTLE = 0.5  # seconds without new matches after which discovery is taken as done
STEP = 0.05  # seconds; longest sleep of the replay loop (reaction time to stop/pause)


def _await_subscribers(publishers: list[Any], patience: float, stop: Callable[[], bool],
                       idle: Callable[[float], None], minimum: int = 0) -> None:
    """Idle until some publisher has subscribers and the counts settled (with ``minimum``:
    until every publisher has that many), or patience ends."""
    start = time.monotonic()
    last: tuple[int, ...] | None = None
    changed = start
    while not stop():
        now = time.monotonic()
        if now - start >= patience:
            return
        counts = tuple(p.get_subscription_count() for p in publishers)
        if minimum > 0:
            if all(c >= minimum for c in counts):
                return
        elif counts != last:
            last, changed = counts, now
        elif any(counts) and now - changed >= SETTLE:
            return
        idle(STEP)


class _Keyboard:
    """Single key presses from the controlling terminal (cbreak mode, restored on close)."""

    def __init__(self) -> None:
        import termios
        import tty

        self.fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)

    @staticmethod
    def usable() -> bool:
        """stdin is a terminal and this process is in its foreground (no SIGTTOU)."""
        try:
            fd = sys.stdin.fileno()
            return os.isatty(fd) and os.tcgetpgrp(fd) == os.getpgrp()
        except (OSError, ValueError, AttributeError):
            return False

    def read(self) -> str:
        """Keys typed since the last call ('' if none); never blocks."""
        import select

        ready, _, _ = select.select([self.fd], [], [], 0)
        return os.read(self.fd, 64).decode(errors='ignore') if ready else ''

    def close(self) -> None:
        import termios

        termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)


class _PlaybackControl:
    """Pause state of one replay, switched by services on the player node or the space key."""

    def __init__(self, node: Node, paused: bool, services: bool, keyboard: bool) -> None:
        self.paused = paused
        self._node = node
        self._services: list[Any] = []
        self._keyboard: _Keyboard | None = None
        if services:
            from std_srvs.srv import Empty, Trigger

            for verb, handler in (('pause', self._pause), ('resume', self._resume),
                                  ('toggle_paused', self._toggle)):
                self._services.append(node.create_service(Empty, f'~/{verb}', handler))
            self._services.append(node.create_service(Trigger, '~/is_paused', self._is_paused))
        if keyboard and _Keyboard.usable():
            try:
                self._keyboard = _Keyboard()
            except OSError:
                self._keyboard = None

    def _pause(self, _request: Any, response: Any) -> Any:
        self.paused = True
        return response

    def _resume(self, _request: Any, response: Any) -> Any:
        self.paused = False
        return response

    def _toggle(self, _request: Any, response: Any) -> Any:
        self.paused = not self.paused
        return response

    def _is_paused(self, _request: Any, response: Any) -> Any:
        response.success = self.paused
        response.message = 'paused' if self.paused else 'playing'
        return response

    def poll(self) -> None:
        """Apply key presses: space toggles pause."""
        if self._keyboard is not None and ' ' in self._keyboard.read():
            self.paused = not self.paused
            self._node.get_logger().info('Paused' if self.paused else 'Resumed')

    def close(self) -> None:
        """Restore the terminal and remove the services."""
        if self._keyboard is not None:
            self._keyboard.close()
            self._keyboard = None
        for service in self._services:
            self._node.destroy_service(service)
        self._services.clear()


class _Timeline:
    """Maps bag time to wall (monotonic) time; a pause shifts the rest of the bag later."""

    def __init__(self, rate: float, stop: Callable[[], bool], clock: _BagClock | None,
                 control: _PlaybackControl, spin: Callable[[float], None] | None) -> None:
        self.rate = rate
        self.stop = stop
        self.clock = clock
        self.control = control
        self._spin = spin
        self.t0 = time.monotonic()
        self.start_ns = 0
        self._paused_at: float | None = None

    def idle(self, seconds: float) -> None:
        """Let time pass, answering the player's services meanwhile when we can spin."""
        if self._spin is not None:
            self._spin(seconds)
        else:
            time.sleep(seconds)

    def restart(self, t0: float, start_ns: int) -> None:
        """Bag time start_ns is due at monotonic time t0 (start of each loop)."""
        self.t0, self.start_ns = t0, start_ns
        if self.clock is not None:
            self.clock.restart(t0, start_ns)

    def wait_for(self, stamp: int) -> bool:
        """Idle until the message stamped stamp is due (pauses included); False on stop."""
        while not self.stop():
            now = time.monotonic()
            self.control.poll()
            if self.control.paused:
                if self._paused_at is None:
                    self._paused_at = now
                if self.clock is not None:
                    self.clock.tick(now, frozen_at=self._paused_at)
                self.idle(STEP)
                continue
            if self._paused_at is not None:  # resumed: everything left moves later
                self.t0 += now - self._paused_at
                self._paused_at = None
                if self.clock is not None:
                    self.clock.t0 = self.t0
            due = self.t0 + (stamp - self.start_ns) / 1e9 / self.rate
            if now >= due:
                return True
            wake = due if self.clock is None else min(due, self.clock.tick(now))
            self.idle(min(STEP, max(0.0, wake - now)))
        return False


class _BagClock:
    """Publishes the bag time on /clock at a fixed wall-clock frequency during replay."""

    def __init__(self, node: Node, hz: float, rate: float) -> None:
        from rosgraph_msgs.msg import Clock

        self._message_class = Clock
        self.publisher = node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.period = 1.0 / hz
        self.rate = rate
        self.t0 = time.monotonic()
        self.start_ns = 0
        self.next_due = self.t0

    def restart(self, t0: float, start_ns: int) -> None:
        """Bag time start_ns corresponds to monotonic time t0."""
        self.t0, self.start_ns, self.next_due = t0, start_ns, time.monotonic()

    def tick(self, now: float, frozen_at: float | None = None) -> float:
        """Publish if due (the bag time at frozen_at while paused); next tick's time."""
        if now >= self.next_due:
            msg = self._message_class()
            at = now if frozen_at is None else frozen_at
            bag_ns = self.start_ns + int(max(0.0, at - self.t0) * self.rate * 1e9)
            msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 10**9)
            self.publisher.publish(msg)
            self.next_due = max(self.next_due + self.period, now)
        return self.next_due
