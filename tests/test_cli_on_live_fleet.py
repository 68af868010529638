"""The `ros2` command against the project's real nodes (issue: ros2 CLI without a full install).

A planner, a mobile picker and a forklift run as separate processes. From the command line we
publish a conflict to the picker (`ros2 topic pub`), see its help request (`ros2 topic echo`),
record the exchange (`ros2 bag record`), count it (`ros2 bag info`) and play it back
(`ros2 bag play`) to a fresh `ros2 topic echo`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warehouse_bringup import fleet as fleet_launch

ROS2 = [sys.executable, "-m", "ros2_lite"]
CONFLICT = ("{conflict_id: cli-1, robot_id: picker_1, description: 'A pallet blocks the aisle',"
            " object_type: pallet, cell: {x: 7, y: 2}, confidence: 1.0, detector: cli}")


@pytest.fixture(scope="module")
def env():
    environment = dict(os.environ, ROS_DOMAIN_ID=str(200 + os.getpid() % 30),
                       PYTHONUNBUFFERED="1")
    environment.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return environment


@pytest.fixture(scope="module")
def live_fleet(env, tmp_path_factory):
    spec = fleet_launch.fleet_from_dict({
        "planner": {"enabled": True},
        "simulator": {"enabled": False},
        "defaults": {"bidding_window": 3.0, "horizon": 40},
        "robots": [
            {"id": "picker_1", "robot_type": "mobile_picker", "start_cell": [7, 0],
             "capabilities": "can navigate; cannot lift pallets", "tasks": ["F(shelf_d)"]},
            {"id": "forklift_1", "start_cell": [1, 1], "tasks": ["F(dock_west)"]},
        ],
    }, "cli-test")
    logs = tmp_path_factory.mktemp("fleet_logs")
    procs = []
    for process in fleet_launch.processes(spec, python=sys.executable):
        out = open(logs / f"{process.name.replace('/', '.')}.log", "w")  # noqa: SIM115
        procs.append((subprocess.Popen(process.argv, env=env, stdout=out,
                                       stderr=subprocess.STDOUT, start_new_session=True), out))
    try:
        # the fleet is up once the robots' nodes are listed
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            nodes = _ros2(env, "node", "list").stdout
            if "/picker_1/help_agent" in nodes and "/forklift_1/help_agent" in nodes:
                break
        else:
            pytest.fail(f"the robots did not come up; logs in {logs}")
        yield logs
    finally:
        for proc, _out in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc, out in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
            out.close()


def _ros2(env, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([*ROS2, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def _background(env, *args: str) -> subprocess.Popen:
    return subprocess.Popen([*ROS2, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_conflict_from_the_cli_becomes_a_recorded_help_request(live_fleet, env, tmp_path):
    echo = _background(env, "topic", "echo", "/help/requests", "help_msgs/msg/HelpRequest",
                       "--once")
    bag_dir = tmp_path / "exchange"
    record = _background(env, "bag", "record", "-o", str(bag_dir), "/help/requests",
                         "/picker_1/help/offers", "/picker_1/conflicts")
    time.sleep(4.0)  # discovery of the new subscribers
    # a few times, like a detector re-reporting: the recorder must discover the publisher
    # while it is alive, and the robot treats repeats of one conflict id as one conflict
    pub = _ros2(env, "topic", "pub", "-r", "2", "-t", "6", "/picker_1/conflicts",
                "help_msgs/msg/Conflict", CONFLICT)
    assert pub.returncode == 0, pub.stderr
    out, err = echo.communicate(timeout=60)
    assert echo.returncode == 0, err
    assert "requester_id: picker_1" in out
    assert "conflict_cell:\n  x: 7\n  y: 2" in out
    assert "- lift pallets" in out
    time.sleep(5.0)  # the forklift's offer
    record.send_signal(signal.SIGINT)
    record.wait(timeout=20)
    info = _ros2(env, "bag", "info", str(bag_dir))
    assert info.returncode == 0, info.stderr
    counts = {line.split("Topic: ")[1].split(" |")[0]: int(line.split("Count: ")[1].split()[0])
              for line in info.stdout.splitlines() if "Topic: " in line}
    assert counts["/help/requests"] >= 1
    assert counts.get("/picker_1/conflicts", 0) >= 1
    assert counts["/picker_1/help/offers"] >= 1

    # play the recorded conflict back: a fresh echo sees it again, fields intact
    replay_echo = _background(env, "topic", "echo", "/picker_1/conflicts",
                              "help_msgs/msg/Conflict", "--once")
    time.sleep(3.0)
    play = _ros2(env, "bag", "play", str(bag_dir), "--topics", "/picker_1/conflicts",
                 timeout=60)
    assert play.returncode == 0, play.stderr
    out, err = replay_echo.communicate(timeout=30)
    assert "conflict_id: cli-1" in out and "detector: cli" in out
    shutil.rmtree(bag_dir, ignore_errors=True)


def test_interface_show_and_unknown_type(live_fleet, env):
    shown = _ros2(env, "interface", "show", "help_msgs/msg/HelpOffer")
    assert shown.returncode == 0
    assert "int32 tau_help" in shown.stdout and "uint8 PLAN_OPTIMAL=1" in shown.stdout
    bad = _ros2(env, "topic", "echo", "/help/requests", "help_msgs/msg/NoSuchType", "--once")
    assert bad.returncode != 0
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_node_and_service_lists_show_the_fleet(live_fleet, env):
    services = _ros2(env, "service", "list").stdout
    assert "/planner/plan_path" in services
    topics = _ros2(env, "topic", "list", "-t").stdout
    assert "/help/requests [help_msgs/msg/HelpRequest]" in topics


if __name__ == "__main__":
    sys.exit(pytest.main([str(Path(__file__))]))
