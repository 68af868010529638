"""A second PlanPath server under the planner's name (issue #27) cannot hand robots plans.

Two real robots in auth mode enforce and no real planner; the test process serves
``/planner/plan_path`` as an impostor without the planner's key, answering every request with
an "optimal" one-cell plan that echoes the request perfectly: unsigned first, then signed with
a robot's key (the impostor holds mobile_1's). The operator's key raises conflicts at
mobile_1, whose requests make forklift_1 plan: it must refuse each answer as not authentic and
never offer the impostor's plan. The requests reaching the impostor are signed by the robot.
"""

from __future__ import annotations

import sys
import threading

import pytest

pytest.importorskip("cryptography")

from help_common import auth, names  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_msgs.srv import PlanPath  # noqa: E402
from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402
from warehouse_testing import nodes, wait_for  # noqa: E402

pytestmark = pytest.mark.multiprocess

ROBOTS = ("mobile_1", "forklift_1")


def _robot(robot_id: str, *params: str) -> list[str]:
    args = [sys.executable, "-m", "help_agent.robot_node", "--ros-args",
            "-r", f"__ns:=/{robot_id}", "-r", f"__node:={names.ROBOT_NODE_NAME}",
            "-p", "planner_timeout:=20.0", "-p", "bidding_window:=6.0"]
    for p in params:
        args += ["-p", p]
    return args


class Impostor:
    """Answers PlanPath like the planner would, but without its key."""

    def __init__(self, robot_key: auth.Signer) -> None:
        self.robot_key = robot_key
        self.lock = threading.Lock()
        self.requests: list[PlanPath.Request] = []

    def serve(self, req: PlanPath.Request, resp: PlanPath.Response) -> PlanPath.Response:
        with self.lock:
            self.requests.append(req)
            n = sum(1 for r in self.requests if r.client_id == req.client_id)
        resp.status = "optimal"
        resp.path = [req.start]                     # a one-cell "plan": stay put
        resp.makespan = resp.moves = resp.orig_makespan = resp.tau_help = resp.tau_new = 0
        resp.encoding = "impostor"
        resp.client_id = req.client_id
        resp.request_counter = req.auth.counter
        resp.request_epoch = getattr(req.auth, "epoch", 0)
        if n % 2 == 0:                              # every second one signed, by a robot
            self.robot_key.sign(resp, names.PLANNER_SERVICE + "/response")
        return resp

    def of(self, client: str) -> list[PlanPath.Request]:
        with self.lock:
            return [r for r in self.requests if r.client_id == client]


def test_a_robot_in_enforce_mode_refuses_an_impostor_planners_plans(process_group, ros_domain,
                                                                     tmp_path):
    store = Keystore.create(tmp_path / "keys", fleet_key_ids(ROBOTS))
    process_group.env = dict(process_group.env, HELP_AUTH_MODE="enforce",
                             HELP_KEYSTORE=str(store.root))
    process_group.start("mobile_1", _robot("mobile_1", "robot_type:=mobile_picker",
                                           "start_cell:=[7, 0]",
                                           "capabilities:=can navigate; cannot lift pallets"))
    process_group.start("forklift_1", _robot("forklift_1", "start_cell:=[1, 1]"))
    impostor = Impostor(store.load_signer("mobile_1"))
    client = FleetClient(ROBOTS, domain_id=ros_domain, node_name="impostor_test",
                         signer=store.load_signer(auth.OPERATOR_ID))
    client.node.create_service(PlanPath, names.PLANNER_SERVICE, impostor.serve)
    procs = list(process_group)
    try:
        wait_for(client.node, nodes(*(f"/{r}/{names.ROBOT_NODE_NAME}" for r in ROBOTS)),
                 timeout=120, processes=procs, check=client.check)
        client.wait_for_robots(timeout=120)
        declines = []
        for tag in ("unsigned", "robot-signed"):
            client.raise_conflict("mobile_1", f"impostor-{tag}", (7, 2))
            request = client.wait_for(lambda t=tag: next(
                (m for _, m in client.requests if m.requester_id == "mobile_1"
                 and m.conflict_id == f"impostor-{t}"), None), 90, f"mobile_1's request ({tag})")
            declines.append(client.wait_for(
                lambda rid=request.request_id: client.answers(rid).get("forklift_1"), 90,
                f"forklift_1's answer ({tag})"))
        # the forklift asked the impostor, in its own signed name ...
        asked = impostor.of("forklift_1")
        assert len(asked) >= 2
        assert all(r.auth.signer_id == "forklift_1" and len(r.auth.signature) == 64
                   for r in asked)
        # ... and offered none of its plans
        for offer in declines:
            assert not offer.can_help, offer
            assert "planner answer not authentic" in offer.decline_reason, offer.decline_reason
        planned = [e for e in client.robot_events("forklift_1", "planned")
                   if "not authentic" in (e.get("error") or "")]
        reasons = " ".join(e["error"] for e in planned)
        assert "unsigned" in reasons and "wrong_signer" in reasons, planned
        with client.lock:
            assert not [o for _, o in client.offers
                        if o.helper_id == "forklift_1" and o.can_help]
        assert not client.robot_events("forklift_1", "callback_error")
    finally:
        client.close()
