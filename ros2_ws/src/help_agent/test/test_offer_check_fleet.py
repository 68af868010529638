"""A lying robot's offer is never awarded (issue #27 point 5), over DDS with real nodes.

Planner, simulator (paused until the fleet is wired), a mobile picker (the requester) and a
forklift, each its own process. The scenario also holds mobile_2, a picker whose published
capabilities say it cannot lift pallets; the test speaks for it (auth off: what a robot whose
key was stolen, or a genuine robot that lies, can send): as soon as mobile_1 asks for help, a
"mobile_2" offer with tau_help = tau_new = 0 arrives, before the forklift's (held back 3 s by a
test fault). Without the requester's offer check that offer wins the auction (cost 0); with it,
mobile_1 records it as a decline, says why in an ``offer_refused`` event, and awards the
forklift.
"""

from __future__ import annotations

import sys
import time

import pytest
from std_msgs.msg import String

from help_common import names
from help_common.constants import Decision
from help_common.qos import PROTOCOL_QOS
from help_msgs.msg import GridCell, HelpConfirmation, HelpOffer
from warehouse_bringup import fleet as fleet_launch
from warehouse_experiments.harness.fleet_client import FleetClient
from warehouse_testing import ProcessGroup, nodes, predicate, republishing, services, wait_for

pytestmark = pytest.mark.multiprocess

PALLET = (7, 4)
LIAR_CELL = (3, 9)
CANNOT_LIFT = "can navigate; cannot lift pallets"
ROBOTS = ("mobile_1", "forklift_1")
FLEET = {
    "planner": {"enabled": True},
    "simulator": {"enabled": True, "parameters": {"step_period": 0.3, "autostart": False},
                  "scenario": {"name": "liar", "pallets": [
                      {"id": "blocker", "cell": list(PALLET)}], "robots": [
                      {"id": "mobile_1", "type": "mobile_picker", "start": [7, 3],
                       "capabilities": CANNOT_LIFT},
                      {"id": "forklift_1", "type": "forklift", "start": [7, 9],
                       "capabilities": "can navigate; can lift pallets"},
                      {"id": "mobile_2", "type": "mobile_picker", "start": list(LIAR_CELL),
                       "capabilities": CANNOT_LIFT}]}},
    "per_robot_nodes": [],
    "defaults": {"bidding_window": 30.0, "horizon": 40},
    "robots": [
        {"id": "mobile_1", "robot_type": "mobile_picker", "start_cell": [7, 3],
         "capabilities": CANNOT_LIFT, "tasks": []},
        {"id": "forklift_1", "start_cell": [7, 9], "tasks": []},
    ],
}


def test_a_lying_robots_zero_cost_offer_is_refused_and_the_forklift_awarded(
        ros_env, ros_domain, tmp_path):
    spec = fleet_launch.fleet_from_dict(FLEET, "liar-test")
    specs = fleet_launch.processes(spec, python=sys.executable, scenario_dir=str(tmp_path))
    group = ProcessGroup(tmp_path / "logs", dict(ros_env, HELP_AUTH_MODE="off",
                                                 WAREHOUSE_HELP_TEST_FAULTS="1"))
    client = None
    try:
        client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="liar_test")
        node = client.node
        to_liar: list[HelpConfirmation] = []
        node.create_subscription(HelpConfirmation,
                                 names.robot_topic("mobile_2", names.CONFIRMATIONS),
                                 to_liar.append, PROTOCOL_QOS)
        lie_pub = node.create_publisher(HelpOffer, names.robot_topic("mobile_1", names.OFFERS),
                                        PROTOCOL_QOS)
        faults = node.create_publisher(
            String, f"/forklift_1/{names.ROBOT_NODE_NAME}/test_faults", 10)
        for process in specs:
            group.start(process.name, process.argv)
        wait_for(node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 services(names.PLANNER_SERVICE), timeout=120, processes=list(group),
                 check=client.check)
        client.start_simulation("mobile_1")
        held = republishing(
            predicate("forklift_1 to apply the offer delay",
                      lambda: client.robot_events("forklift_1", "test_faults")),
            [(faults, String(data='{"offer_delay": 3.0}'))])
        client.wait_for(lambda: held.check(None)[0], 30, held.what)

        sent = [-1.0]

        def request():               # the conflict topic is volatile: re-send until asked
            got = next((m for _, m in client.requests if m.requester_id == "mobile_1"), None)
            if got is None and time.monotonic() - sent[0] >= 1.0:
                sent[0] = time.monotonic()
                client.raise_conflict("mobile_1", "c1", PALLET)
            return got

        request = client.wait_for(request, 60, "mobile_1's help request")
        rid = request.request_id
        lie = HelpOffer(request_id=rid, helper_id="mobile_2", attempt=request.attempt,
                        can_help=True, offer_text="I will move the pallet at once",
                        capabilities_used=["lift pallets"],
                        helper_cell=GridCell(x=LIAR_CELL[0], y=LIAR_CELL[1]),
                        distance_to_conflict=0, help_stl="pnp(help_site, drop_site)",
                        stl_source="template", tau_help=0, tau_new=0,
                        plan_status=HelpOffer.PLAN_OPTIMAL)
        refused = republishing(
            predicate("mobile_1 to refuse the lie",
                      lambda: client.robot_events("mobile_1", "offer_refused")),
            [(lie_pub, lie)], period=0.2)
        event = client.wait_for(lambda: refused.check(None)[0]
                                and client.robot_events("mobile_1", "offer_refused"), 30,
                                refused.what)[0]
        assert event["helper_id"] == "mobile_2" and event["request_id"] == rid
        assert "own state says it cannot lift pallets" in event["reason"]

        committed = client.committed(rid, timeout=90)
        assert committed.helper_id == "forklift_1"
        accepted = [c.helper_id for c in client.confs(rid)
                    if c.decision == int(Decision.ACCEPT)]
        assert accepted == ["forklift_1"]
        assert not [c for c in to_liar if c.decision == int(Decision.ACCEPT)]
        declines = client.robot_events("mobile_1", "decline")
        assert any(d.get("helper_id") == "mobile_2" for d in declines)
        assert not [e for e in client.events if e.get("event") in ("callback_error",
                                                                    "plan_check_failed")]
    finally:
        if client is not None:
            client.close()
        group.stop()
    group.assert_healthy()
