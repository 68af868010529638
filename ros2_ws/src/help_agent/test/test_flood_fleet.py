"""A compromised robot's signed request flood over DDS (issue #27): the genuine round wins.

Planner and four robot processes (auth mode ``warn``: every robot signs and verifies). The test
holds mobile_2's key from the fleet keystore and, as that compromised robot, publishes 300
validly signed HelpRequests while mobile_1 (a picker) asks for help with a real conflict. Live,
every forklift planned all 300 and the genuine round missed its planner answers; with the
request intake (rate limit per requester, one pricing per requester, a bound on pricings) the
genuine round must commit within two bidding windows, and each forklift reports its drops.
Nothing waits a fixed time.
"""

from __future__ import annotations

import sys
import time

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("cryptography")

from help_common import names  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_msgs.msg import GridCell, HelpRequest  # noqa: E402
from help_msgs.srv import PlanPath  # noqa: E402
from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402

pytestmark = pytest.mark.multiprocess

X_C = (7, 4)
WINDOW = 8.0                       # mobile_1's bidding window (s)
FLOOD = 300
ROBOTS: dict[str, dict] = {
    "mobile_1": {"robot_type": "mobile_picker", "start_cell": [7, 3],
                 "capabilities": "can navigate; cannot lift pallets"},
    "forklift_1": {"robot_type": "forklift", "start_cell": [7, 9],
                   "capabilities": "can navigate; can lift pallets",
                   "tasks": ["F(staging_east)"]},
    "forklift_2": {"robot_type": "forklift", "start_cell": [12, 1],
                   "capabilities": "can navigate; can lift pallets", "tasks": ["F(dock_east)"]},
    "forklift_3": {"robot_type": "forklift", "start_cell": [7, 8],
                   "capabilities": "can navigate; can lift pallets", "tasks": ["F(dock_east)"]},
}
FORKLIFTS = [r for r in ROBOTS if r.startswith("forklift")]
COMMON = {"bidding_window": WINDOW, "max_attempts": 1, "horizon": 35,
          "planner_timeout": 60.0, "plan_time_limit": 30.0}


def _ros_value(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in value) + "]"
    return str(value)


def _flood_request(i: int) -> HelpRequest:
    return HelpRequest(request_id=f"mobile_2-flood-{i}", requester_id="mobile_2", attempt=0,
                       description="help me", conflict_id=f"flood-{i}",
                       conflict_description="a pallet blocks the aisle",
                       conflict_cell=GridCell(x=X_C[0], y=X_C[1]),
                       required_capabilities=["lift pallets"],
                       requester_capabilities="can navigate; cannot lift pallets",
                       bidding_window=2.0)


def _wait_for_peers(obs: FleetClient) -> None:
    """Every robot sees every other one (a reset makes each report its view)."""
    obs.reset(list(ROBOTS), timeout=60)

    def settled() -> bool:
        for robot in ROBOTS:
            seen = [e for e in obs.robot_events(robot) if e.get("event") in ("reset", "peers")]
            view = seen[-1].get("peers", seen[-1].get("live")) if seen else None
            if view is None or set(view) != set(ROBOTS) - {robot}:
                return False
        return True

    obs.wait_for(settled, 60, "every robot to see the whole fleet")


def test_a_signed_flood_does_not_starve_a_genuine_round(process_group, ros_domain,
                                                        tmp_path):
    store = Keystore.create(tmp_path / "keys", fleet_key_ids([*ROBOTS, "mobile_2"]))
    env = {**process_group.env, "HELP_AUTH_MODE": "warn",
           "HELP_KEYSTORE": str(store.root.resolve()), "PYTHONUNBUFFERED": "1"}
    procs = [process_group.start("planner", [
        sys.executable, "-m", "stl_planner.planner_node", "--ros-args",
        "-r", f"__ns:=/{names.PLANNER_NAMESPACE}"], env=env)]
    for robot, params in ROBOTS.items():
        argv = [sys.executable, "-m", "help_agent.robot_node", "--ros-args",
                "-r", f"__ns:=/{robot}"]
        for key, value in {**COMMON, **params}.items():
            argv += ["-p", f"{key}:={_ros_value(value)}"]
        procs.append(process_group.start(robot, argv, env=env))
    obs = FleetClient(ROBOTS, domain_id=ros_domain, node_name="flood_test")
    try:
        obs.wait_for_robots(timeout=120)
        planner = obs.node.create_client(PlanPath, names.PLANNER_SERVICE)
        assert planner.wait_for_service(timeout_sec=60), "the planner node did not come up"
        since = time.monotonic()
        _wait_for_peers(obs)
        obs.wait_ready(list(ROBOTS), since=since, timeout=90)
        obs.clear()
        flooder = store.load_signer("mobile_2")
        start = time.monotonic()
        for i in range(FLOOD):
            if i == FLOOD // 2:
                obs.raise_conflict("mobile_1", "c-genuine", X_C)
            obs.request_pub.publish(flooder.sign(_flood_request(i), names.HELP_REQUESTS))
        # the genuine round as mobile_1 itself reports it (its events, one clock): this
        # observer's own reader of /help/requests is swamped by the 300 flood copies it sent,
        # so the genuine request can be pushed out of its history before it is taken
        request = obs.wait_for(lambda: next(
            (e for e in obs.robot_events("mobile_1", "request")
             if e.get("conflict_id") == "c-genuine"), None), 30, "mobile_1's genuine request")
        rid = request["request_id"]
        committed = obs.wait_for(lambda: next(
            (e for e in obs.robot_events("mobile_1", "committed")
             if e.get("request_id") == rid), None), 4 * WINDOW + 30, f"the commitment of {rid}")
        assert committed["helper_id"] in FORKLIFTS
        took = committed["t"] - request["t"]
        assert took <= 2 * WINDOW, f"the genuine round took {took:.1f} s under the flood"
        for robot in FORKLIFTS:
            # each forklift priced only a few of the flood and said so in its events
            obs.wait_for(lambda robot=robot: any(
                e.get("reason") == "rate limit" and e.get("requester_id") == "mobile_2"
                for e in obs.robot_events(robot, "request_dropped")), 30,
                f"{robot} to report the rate-limited flood")
            priced = [e for e in obs.robot_events(robot, "request_received")
                      if e.get("requester_id") == "mobile_2"]
            # the bucket (robot defaults): a burst of 16, then 2 a second (and a pricing that
            # waited its turn)
            assert len(priced) <= 16 + 2 * (time.monotonic() - start) + 2, (robot, len(priced))
        with obs.lock:
            errors = [e for e in obs.events if e.get("event") == "callback_error"]
        assert errors == [], "a callback raised: a bug"
        for proc in procs:
            assert proc.poll() is None, proc.log_tail()
    finally:
        obs.close()
