"""The test support itself: leases are exclusive and survive a SIGKILL of their holder, waits
fail with what they saw, dead processes fail waits at once, health checks catch bad exits and
tracebacks, strict mode turns a skip into a failure."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest
from std_msgs.msg import String

from warehouse_testing import (
    CallbackError,
    NotReady,
    ProcessGroup,
    TestNode,
    assert_never,
    domains,
    matched,
    nodes,
    predicate,
    republishing,
    strict,
    subscribers,
    wait_for,
)


def test_leases_are_exclusive_and_in_the_safe_range(tmp_path):
    leases = [domains.allocate(tmp_path) for _ in range(5)]
    ids = [lease.domain_id for lease in leases]
    assert len(set(ids)) == 5 and all(50 <= i <= 101 for i in ids)   # the project's test block
    leases[0].release()
    leases[0].release()                      # idempotent
    again = domains.allocate(tmp_path)
    assert again.domain_id not in ids[1:]
    for lease in [again, *leases[1:]]:
        lease.release()


def test_all_ids_taken_is_a_clear_error(tmp_path, monkeypatch):
    # the lock files alone decide here: another suite on this machine may really be using
    # domains 50-51 (the graph probe has its own test below)
    monkeypatch.setattr(domains, "domain_in_use", lambda _d: False)
    monkeypatch.setattr(domains, "LAST_ID", domains.FIRST_ID + 1)
    held = [domains.allocate(tmp_path), domains.allocate(tmp_path)]
    with pytest.raises(RuntimeError, match="all ROS domain ids 50..51 are leased"):
        domains.allocate(tmp_path)
    for lease in held:
        lease.release()


def test_a_killed_holder_gives_its_id_back(tmp_path):
    """Another process holds every id; once SIGKILLed, its ids are free again."""
    code = textwrap.dedent(f"""
        import sys, time
        from warehouse_testing import domains
        domains.domain_in_use = lambda _d: False      # only the lock files count here
        domains.LAST_ID = domains.FIRST_ID + 2
        held = [domains.allocate(__import__('pathlib').Path({str(tmp_path)!r}))
                for _ in range(3)]
        print('held', flush=True)
        time.sleep(600)
    """)
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        for _ in range(3):
            with pytest.raises(OSError):     # each lock file is held by the other process
                import fcntl
                import os
                fd = os.open(tmp_path / f"{domains.FIRST_ID + _}.lock", os.O_RDWR)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                finally:
                    os.close(fd)
    finally:
        holder.kill()
        holder.wait()
    lease = domains.allocate(tmp_path)
    assert 1 <= lease.domain_id <= 101
    lease.release()


def test_a_domain_with_a_running_participant_is_skipped(tmp_path, monkeypatch, ros_domain):
    """A DDS participant started without a lease (here: this module's own) makes its domain
    busy for the allocator."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("squatter", context=context)
    try:
        assert domains.domain_in_use(ros_domain)
        monkeypatch.setattr(domains, "FIRST_ID", ros_domain)
        monkeypatch.setattr(domains, "LAST_ID", ros_domain)
        with pytest.raises(RuntimeError, match="leased or in use"):
            domains.allocate(tmp_path)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_ros_env_does_not_touch_os_environ(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")
    env = domains.ros_env(42)
    assert env["ROS_DOMAIN_ID"] == "42" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    import os
    assert os.environ["ROS_DOMAIN_ID"] == "0"


def test_wait_for_lists_what_it_saw():
    values = {"n": 0}
    with pytest.raises(NotReady) as err:
        wait_for(None, predicate("n reaches 3", lambda: values["n"] >= 3,
                                 seen=lambda: f"n = {values['n']}"), timeout=0.2)
    assert "n reaches 3: n = 0" in str(err.value)
    values["n"] = 3
    assert wait_for(None, predicate("n reaches 3", lambda: values["n"] >= 3)) < 0.5


class _CountingPublisher:
    """A publisher stand-in: a reader is matched once ``readers`` is set; counts copies sent."""

    def __init__(self) -> None:
        self.readers = 0
        self.sent: list[str] = []

    def get_subscription_count(self) -> int:
        return self.readers

    def publish(self, msg: str) -> None:
        self.sent.append(msg)


def test_republishing_sends_again_until_the_condition_holds():
    pub = _CountingPublisher()
    received = {"n": 0}
    cond = republishing(predicate("two copies arrived", lambda: received["n"] >= 2),
                        [(pub, "hello")], period=0.0)
    assert cond.check(None)[0] is False and pub.sent == []      # no reader yet: nothing sent
    pub.readers = 1
    for _ in range(3):
        cond.check(None)
    assert pub.sent == ["hello"] * 3
    received["n"] = 2
    assert cond.check(None)[0] is True and len(pub.sent) == 3  # holds: no further copy
    idle = _CountingPublisher()
    slow = republishing(predicate("never", lambda: False), [(idle, "x"), (pub, "y")],
                        period=3600.0)
    slow.check(None)
    idle.readers = 1                  # a writer that matches late is not held back a period
    slow.check(None)
    slow.check(None)
    assert idle.sent == ["x"] and pub.sent.count("y") == 1      # at most once per period


def test_a_dead_process_fails_the_wait_at_once(tmp_path):
    group = ProcessGroup(tmp_path)
    proc = group.start("crasher", [sys.executable, "-c", "raise SystemExit('boom')"])
    start = time.monotonic()
    with pytest.raises(NotReady, match="crasher exited with 1"):
        wait_for(None, predicate("never", lambda: False), timeout=30, processes=[proc])
    assert time.monotonic() - start < 15
    group.stop()
    assert any("exited with 1" in p for p in group.problems())


def test_health_check_catches_tracebacks_and_accepts_declared_kills(tmp_path):
    group = ProcessGroup(tmp_path)
    noisy = group.start("noisy", [sys.executable, "-c",
                                  "import traceback\ntry:\n 1/0\nexcept Exception:\n"
                                  " traceback.print_exc()"])
    sleeper = group.start("sleeper", [sys.executable, "-c", "import time; time.sleep(600)"])
    noisy.popen.wait(timeout=30)
    sleeper.expect_exit(-signal.SIGKILL)
    sleeper.signal(signal.SIGKILL)
    sleeper.popen.wait(timeout=30)
    group.stop()
    problems = group.problems()
    assert len(problems) == 1 and "noisy logged a traceback" in problems[0]
    assert "ZeroDivisionError" in problems[0]             # the log tail comes with it
    with pytest.raises(AssertionError, match="unhealthy processes"):
        group.assert_healthy()


def test_sigint_stops_a_python_child_cleanly(tmp_path):
    with ProcessGroup(tmp_path) as group:
        proc = group.start("idle", [sys.executable, "-c",
                                    "import time\nprint('up', flush=True)\ntry:\n"
                                    " time.sleep(600)\nexcept KeyboardInterrupt:\n pass"])
        wait_for(None, predicate("the child is up", lambda: "up" in proc.log_text()),
                 processes=[proc])
    assert proc.returncode == 0


def test_strict_mode_turns_a_skip_into_a_failure(monkeypatch):
    monkeypatch.delenv(strict.STRICT_ENV, raising=False)
    with pytest.raises(pytest.skip.Exception, match="no_such_module_xyz"):
        strict.optional_dependency("no_such_module_xyz")
    monkeypatch.setenv(strict.STRICT_ENV, "1")
    with pytest.raises(pytest.fail.Exception, match="WAREHOUSE_HELP_STRICT=1"):
        strict.optional_dependency("no_such_module_xyz")
    with pytest.raises(pytest.fail.Exception, match="the model not found"):
        strict.optional_file("/nonexistent/model.gguf", "the model")
    assert strict.optional_dependency("json").dumps([]) == "[]"


@pytest.mark.multiprocess
def test_graph_conditions_and_callback_errors(ros_domain):
    with TestNode(ros_domain, "talker_side") as talker, TestNode(ros_domain, "listener") as lis:
        got: list[str] = []

        def on_msg(msg: String) -> None:
            if msg.data == "bad":
                raise ValueError("callback bug")
            got.append(msg.data)

        sub = lis.node.create_subscription(String, "/wt/chatter", on_msg, 10)
        pub = talker.node.create_publisher(String, "/wt/chatter", 10)
        # matched on both sides (DDS matches each side on its own): one copy then arrives
        wait_for(talker, nodes("/listener", "/talker_side"), subscribers("/wt/chatter"),
                 matched(pub), matched(sub), timeout=30)
        pub.publish(String(data="hello"))
        took = wait_for(lis, predicate("hello arrived", lambda: got == ["hello"]), timeout=30)
        assert_never(lis, predicate("a second message", lambda: len(got) > 1),
                     duration=max(took, 0.2))
        with pytest.raises(NotReady, match="nodes \\['/nobody'\\].*nodes seen: .*/listener"):
            wait_for(talker, nodes("/nobody"), timeout=0.3)
        pub.publish(String(data="bad"))
        with pytest.raises(CallbackError, match="callback bug"):
            wait_for(lis, predicate("never", lambda: False), timeout=30)
        lis.errors.clear()
