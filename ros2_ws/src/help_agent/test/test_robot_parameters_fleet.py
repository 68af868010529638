"""A real robot node in auth mode enforce (issue #27 points 2 and 3), over DDS.

One robot process (no planner, no simulator) with a fleet keystore; the test plays a local
process without a key (``ros2 param set``), a peer robot (its own key) and the operator. In
enforce mode set_parameters changes nothing (map_file, capabilities, bidding_window refused
with the reason), only a ~/control request signed by the operator does, and that one is held
to the same bounds and file rules: an oversize or infinite value, a file outside the map
folders or a FIFO inside them is refused with a reason that quotes nothing, and the robot
keeps answering.
"""

from __future__ import annotations

import json
import math
import os
import sys

import pytest

pytest.importorskip("cryptography")

from help_common import auth  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_msgs.srv import Control  # noqa: E402
from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402
from warehouse_testing import ProcessGroup  # noqa: E402

pytestmark = pytest.mark.multiprocess

ROBOT = "pf_forklift"
SECRET = "db_password: hunter2-very-secret"
MAP = """name: tiny
grid:
  - "......"
  - ".#...."
  - "......"
regions:
  dock: [[5, 2]]
"""


@pytest.fixture(scope="module")
def enforced(ros_env, ros_domain, tmp_path_factory):
    """The robot in enforce mode (map_dir = a folder of the test) and an operator client."""
    tmp = tmp_path_factory.mktemp("param_fleet")
    store = Keystore.create(tmp / "keys", fleet_key_ids([ROBOT]))
    maps = tmp / "maps"
    maps.mkdir()
    (maps / "tiny.yaml").write_text(MAP)
    secret = tmp / "secret.yaml"
    secret.write_text(SECRET + "\n")
    os.symlink(secret, maps / "link.yaml")
    os.mkfifo(maps / "pipe.yaml")
    env = dict(ros_env, HELP_AUTH_MODE="enforce", HELP_KEYSTORE=str(store.root))
    group = ProcessGroup(tmp / "logs", env)
    client = None
    try:
        group.start(ROBOT, [sys.executable, "-m", "help_agent.robot_node", "--ros-args",
                            "-r", f"__ns:=/{ROBOT}", "-p", "start_cell:=[0,9]",
                            "-p", "planner_service:=/no_planner/plan_path",
                            "-p", f"map_dir:={maps}"])
        client = FleetClient([ROBOT], domain_id=ros_domain, node_name="param_fleet_test",
                             signer=store.load_signer(auth.OPERATOR_ID))
        # a lone robot: nobody writes to its inboxes, so wait for its state, not the wiring
        client.wait_for(lambda: ROBOT in client.states, 90, f"{ROBOT}'s state")
        yield client, store, maps, tmp
        assert not client.robot_events(ROBOT, "callback_error")
    finally:
        if client is not None:
            client.close()
        group.stop()
    group.assert_healthy()


def test_set_parameters_is_refused_in_enforce_mode(enforced):
    client, _store, maps, tmp = enforced
    for name, value in (("map_file", str(tmp / "secret.yaml")),
                        ("capabilities", "can navigate; cannot lift pallets"),
                        ("bidding_window", 30.0), ("strategy", "closest"),
                        ("tasks", ["F(dock_west)"])):
        with pytest.raises(ValueError, match=f"{name} is read-only in auth mode enforce: use "
                                             "the signed ~/control service"):
            client.set_params(ROBOT, signed=False, **{name: value})
    with pytest.raises(ValueError, match="read-only"):
        client.set_params(ROBOT, signed=False, map_dir="/")


def test_control_needs_the_operator_key(enforced):
    client, store, _maps, _tmp = enforced
    argument = json.dumps({"strategy": "closest"})
    name = f"/{ROBOT}/help_agent/control"
    unsigned = client.call(client._control_clients[ROBOT],
                           Control.Request(command=Control.Request.CONFIGURE, argument=argument))
    assert not unsigned.success and "unsigned" in unsigned.message
    peer = store.load_signer(ROBOT).sign(
        Control.Request(command=Control.Request.CONFIGURE, argument=argument), name)
    answer = client.call(client._control_clients[ROBOT], peer)
    assert not answer.success and "wrong_signer" in answer.message
    genuine = client.signer.sign(
        Control.Request(command=Control.Request.CONFIGURE, argument=argument), name)
    assert client.call(client._control_clients[ROBOT], genuine).success
    replayed = client.call(client._control_clients[ROBOT], genuine)
    assert not replayed.success and "replay" in replayed.message
    client.set_params(ROBOT, strategy="optimal")


def test_signed_configure_is_held_to_the_same_bounds(enforced):
    client, _store, maps, tmp = enforced
    refused = [
        ({"capabilities": "x" * 100_000}, "capabilities has 100000 chars (limit 2000)"),
        ({"bidding_window": math.inf}, "bidding_window must be a finite number"),
        ({"horizon": 100_000_000}, "horizon must be <= 1000"),
        ({"encoding": "bogus"}, "encoding 'bogus' is not one of"),
        ({"map_file": str(tmp / "secret.yaml")}, "not a file under the allowed folders"),
        ({"map_file": str(maps / "link.yaml")}, "not a file under the allowed folders"),
        ({"map_file": "/dev/zero"}, "not a file under the allowed folders"),
        ({"map_file": str(maps / "pipe.yaml")}, "is not a regular file"),
        ({"map_dir": str(tmp)}, "map_dir is read-only"),
    ]
    for values, words in refused:
        with pytest.raises(ValueError) as info:
            client.set_params(ROBOT, **values)
        assert words in str(info.value), (values, str(info.value))
        assert "hunter2" not in str(info.value)
    # nothing was applied, and the robot still answers at once (the FIFO did not block it)
    client.set_params(ROBOT, strategy="optimal", call_timeout=10.0)
    assert not client.robot_events(ROBOT, "parameters") or all(
        "capabilities" not in e.get("changed", []) for e in client.robot_events(ROBOT,
                                                                                "parameters"))


def test_signed_configure_applies_and_resets_like_set_parameters(enforced):
    client, _store, maps, _tmp = enforced
    import time

    since = time.monotonic()
    client.set_params(ROBOT, map_file=str(maps / "tiny.yaml"), start_cell=[2, 1], tasks=[],
                      capabilities="can navigate; can lift pallets")
    client.wait_ready([ROBOT], since=since, timeout=60)
    client.wait_for(lambda: (client.states[ROBOT].cell.x, client.states[ROBOT].cell.y)
                    == (2, 1), 30, "the state at the new start cell")
    changed = [e for e in client.robot_events(ROBOT, "parameters") if e["_received"] >= since]
    assert changed and {"map_file", "start_cell", "capabilities"} <= set(changed[-1]["changed"])
    # a start cell that is an obstacle of the new map is refused against that map
    with pytest.raises(ValueError, match="not a free cell of map 'tiny'"):
        client.set_params(ROBOT, start_cell=[1, 1])
    # the signed RESET works where ~/reset is off
    before = client.states[ROBOT].plan_revision
    client.reset([ROBOT], timeout=30)
    assert client.states[ROBOT].plan_revision > before
