"""A bag recorder killed with SIGKILL (no chance to close the bag) leaves a readable result:
``ros2 bag info`` either reads what was written or fails with one clear line, never a
traceback or a hang."""

from __future__ import annotations

import re
import signal
import subprocess
import sys

import pytest
from rclpy.duration import Duration
from std_msgs.msg import String

from warehouse_testing import matched, subscribers, wait_for

pytestmark = pytest.mark.multiprocess

ROS2 = [sys.executable, "-m", "ros2_lite"]
TOPIC = "/bag_kill/chatter"
SENT = 20


def test_info_on_a_bag_whose_recorder_was_sigkilled(ros_env, ros_node, tmp_path):
    pub = ros_node.node.create_publisher(String, TOPIC, 10)
    bag = tmp_path / "killed"
    recorder = subprocess.Popen([*ROS2, "bag", "record", "-o", str(bag), TOPIC], env=ros_env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
    try:
        # the recorder subscribes once it sees this publisher
        wait_for(ros_node, subscribers(TOPIC), matched(pub), timeout=60, processes=[recorder])
        for i in range(SENT):
            pub.publish(String(data=f"message {i}"))
        # every message sent is acknowledged by the reliable reader before the kill
        assert pub.wait_for_all_acked(Duration(seconds=30))
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=30)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait(timeout=30)
    assert recorder.returncode == -signal.SIGKILL

    info = subprocess.run([*ROS2, "bag", "info", str(bag)], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert "Traceback" not in info.stderr + info.stdout, info.stderr
    if info.returncode == 0:
        counts = [int(n) for n in re.findall(r"Count: (\d+)", info.stdout)]
        topic_lines = [line for line in info.stdout.splitlines() if "Topic: " in line]
        assert all(TOPIC in line for line in topic_lines), info.stdout
        assert all(0 <= n <= SENT for n in counts), info.stdout
    else:
        lines = info.stderr.strip().splitlines()
        assert len(lines) == 1, info.stderr                    # one readable line
        assert str(bag.name) in lines[0] or "bag" in lines[0].lower(), lines[0]
