"""Fleet security (issue #12) over DDS: with ``auth_mode: enforce`` an outside process that
publishes unsigned, wrongly signed or replayed messages changes nothing, and the genuine
signed path still works.

Part 1 (runs now): the simulator and the mobile picker's conflict detector as real processes
in enforce mode. The test node plays the genuine robot (it holds mobile_1's key from the
fleet keystore), the operator (the operator key drives the simulator through the signed
~/control service) and the outsider (no key, another robot's key, a key of its own).

Part 2 (``test_fleet_resolves_conflict_and_ignores_outsiders``): the issue's "done when" with a
planner, the simulator, a detector and two robots (help_agent.robot_node, which signs and
verifies through help_common.secure_io).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cryptography")

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from help_common import auth, names  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_common.qos import CONFLICT_QOS, STATE_QOS, WORLD_QOS  # noqa: E402
from help_msgs.msg import Conflict, GridCell, RobotState, WorldState  # noqa: E402
from help_msgs.srv import Control  # noqa: E402
from warehouse_testing import (  # noqa: E402
    ProcessGroup,
    TestNode,
    predicate,
    publishers,
    republishing,
    services,
    subscribers,
    wait_for,
)

pytestmark = pytest.mark.multiprocess

SCENARIO = """
name: security
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0]}
pallets:
  - {id: blocker, cell: [7, 3]}
"""
ROBOTS = ["mobile_1", "forklift_1"]


@pytest.fixture(scope="module")
def keystore(tmp_path_factory) -> Keystore:
    return Keystore.create(tmp_path_factory.mktemp("fleet") / "keys", fleet_key_ids(ROBOTS))


@pytest.fixture(scope="module")
def secure_sim(ros_env, ros_domain, keystore, tmp_path_factory):
    """sim_node and mobile_1's detector in auth mode enforce, and an observer node."""
    scenario = tmp_path_factory.mktemp("scn") / "scenario.yaml"
    scenario.write_text(SCENARIO)
    env = dict(ros_env, HELP_AUTH_MODE="enforce", HELP_KEYSTORE=str(keystore.root))
    group = ProcessGroup(tmp_path_factory.mktemp("logs"), env)
    group.start("sim", [sys.executable, "-m", "warehouse_sim.sim_node", "--ros-args",
                        "-p", f"scenario_file:={scenario}", "-p", "autostart:=false",
                        # the test speaks for mobile_1 with single states, no heartbeat: the
                        # liveness rule (test_sim_liveness) would halt it while bags replay
                        "-p", "robot_timeout:=0.0"])
    group.start("detector", [sys.executable, "-m", "warehouse_sim.detector_node",
                             "--ros-args", "-r", "__ns:=/mobile_1"])
    node = TestNode(ros_domain, "security_test")
    try:
        harness = Harness(node, group, keystore)
        harness.control_answers()
        yield harness
    finally:
        node.close()
        group.stop()
    group.assert_healthy()
    node.check()


class Harness:
    """The observer: latest world state, drop counters of both nodes, signed control."""

    def __init__(self, tn: TestNode, group: ProcessGroup, keystore: Keystore) -> None:
        self.tn, self.group, self.keystore = tn, group, keystore
        self.procs = list(group)
        self.worlds: list[WorldState] = []
        self.conflicts: list[Conflict] = []
        self.drops: dict[str, dict] = {}
        node = tn.node
        node.create_subscription(WorldState, names.WORLD_STATE, self.worlds.append, WORLD_QOS)
        node.create_subscription(Conflict, "/mobile_1/conflicts", self.conflicts.append,
                                 CONFLICT_QOS)
        for who, topic in (("sim", "/warehouse_sim/auth_drops"),
                           ("detector", "/mobile_1/conflict_detector/auth_drops")):
            node.create_subscription(String, topic,
                                     lambda m, w=who: self.drops.__setitem__(w, json.loads(m.data)),
                                     STATE_QOS)
        self.control = node.create_client(Control, names.SIM_CONTROL)
        self.operator = keystore.load_signer(auth.OPERATOR_ID)
        self.robot = keystore.load_signer("mobile_1")
        self.verifier = keystore.verifier()

    def wait(self, *conditions, timeout: float = 60.0) -> float:
        return wait_for(self.tn, *conditions, timeout=timeout, processes=self.procs)

    def call(self, client, request, timeout: float = 60.0):
        self.wait(services(client.srv_name), timeout=timeout)
        future = client.call_async(request)
        self.wait(predicate(f"an answer of {client.srv_name}", future.done), timeout=timeout)
        return future.result()

    def control_answers(self, timeout: float = 60.0) -> None:
        """Send a signed PAUSE, freshly signed each time, until the simulator answers one.

        Why: a request sent right after the service became visible can be lost before the
        server's reader matched this client (the first test of this module, run alone, waited
        60 s for an answer that never came); a Control request cannot simply be re-sent, as
        the second copy would be a replay."""
        self.wait(services(self.control.srv_name), timeout=timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            future = self.control.call_async(
                self.control_request(Control.Request.PAUSE, self.operator))
            try:
                self.wait(predicate("an answer to a signed PAUSE", future.done), timeout=5.0)
                return
            except AssertionError:
                continue
        raise AssertionError(f"the simulator answered no signed PAUSE within {timeout} s")

    def control_request(self, command: int, signer: auth.Signer | None = None,
                        argument: str = "") -> Control.Request:
        request = Control.Request(command=command, argument=argument)
        if signer is not None:
            signer.sign(request, names.SIM_CONTROL)
        return request

    def step(self) -> int:
        response = self.call(self.control, self.control_request(Control.Request.STEP,
                                                                self.operator))
        assert response.success, response.message
        return int(response.message.split()[-1])

    def mobile_1(self) -> RobotState | None:
        return next((r for r in self.worlds[-1].robots if r.robot_id == "mobile_1"), None) \
            if self.worlds else None

    def world(self, what: str, fn):
        return predicate(what, lambda: bool(self.worlds) and fn(self.worlds[-1]),
                         seen=lambda: f"last: {self.worlds[-1] if self.worlds else None}")

    def count(self, who: str, reason: str) -> int:
        return self.drops.get(who, {}).get("by_reason", {}).get(reason, 0)

    def dropped(self, who: str, reason: str, at_least: int):
        return predicate(f"{who} dropped {at_least} x {reason}",
                         lambda: self.drops.get(who, {}).get("by_reason", {}).get(reason, 0)
                         >= at_least, seen=lambda: str(self.drops.get(who)))

    def publish_once(self, msg_type, topic: str, msg, qos) -> None:
        """Publish on a fresh writer once the simulator or detector reads the topic."""
        pub = self.tn.node.create_publisher(msg_type, topic, qos)
        self.wait(predicate(f"a reader of {topic}", lambda: pub.get_subscription_count() > 0))
        pub.publish(msg)


    def publish_until(self, msg_type, topic: str, msg, qos, condition) -> None:
        """Publish ``msg`` once a second until ``condition`` holds (a best-effort reader, such
        as the detector's world-state subscription, may miss a single copy)."""
        pub = self.tn.node.create_publisher(msg_type, topic, qos)
        self.wait(republishing(condition, [(pub, msg)]), timeout=90.0)


def state(revision: int, cells: list[tuple[int, int]]) -> RobotState:
    return RobotState(robot_id="mobile_1", robot_type="mobile_picker",
                      capabilities="can navigate; cannot lift pallets", cell=GridCell(x=7, y=0),
                      status="executing", plan_revision=revision,
                      plan=[GridCell(x=x, y=y) for x, y in cells])


def test_world_state_is_signed_by_the_simulator(secure_sim):
    h = secure_sim
    h.wait(h.world("/world/state with mobile_1", lambda w: h.mobile_1() is not None))
    world = h.worlds[-1]
    assert world.auth.signer_id == auth.SIMULATOR_ID
    assert h.verifier.verify(world, names.WORLD_STATE, auth.SIMULATOR_ID).ok
    # the unsigned services are not offered in enforce mode; the signed one is
    h.wait(services(names.SIM_CONTROL))
    offered = {n for n, _ in h.tn.node.get_service_names_and_types()}
    assert not offered & {names.SIM_RESET, names.SIM_STEP, names.SIM_PAUSE}, offered


def test_parameters_are_read_only_and_control_needs_the_operator_key(secure_sim):
    h = secure_sim
    h.wait(h.world("/world/state", lambda w: True))
    start_step = h.worlds[-1].step
    set_params = h.tn.node.create_client(SetParameters, "/warehouse_sim/set_parameters")
    request = SetParameters.Request(parameters=[Parameter(
        name="scenario_yaml", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                   string_value="robots: []"))])
    result = h.call(set_params, request).results[0]
    assert not result.successful and "read-only" in result.reason

    unsigned = h.call(h.control, h.control_request(Control.Request.STEP))
    assert not unsigned.success and "unsigned" in unsigned.message
    robot_signed = h.call(h.control, h.control_request(Control.Request.STEP, h.robot))
    assert not robot_signed.success and "wrong_signer" in robot_signed.message
    genuine = h.control_request(Control.Request.STEP, h.operator)
    assert h.call(h.control, genuine).success
    replayed = h.call(h.control, genuine)
    assert not replayed.success and "replay" in replayed.message
    h.wait(h.world(f"step {start_step + 1}", lambda w: w.step == start_step + 1))
    # one step, not three; and the world is still the security scenario
    assert h.worlds[-1].step == start_step + 1 and list(h.worlds[-1].pallet_ids) == ["blocker"]
    reset = h.call(h.control, h.control_request(Control.Request.RESET, h.operator))
    assert reset.success
    h.wait(h.world("step 0 after the signed reset", lambda w: w.step == 0))
    # the refusals are counted (and published on ~/auth_drops)
    h.wait(h.dropped("sim", "unsigned", 1), h.dropped("sim", "wrong_signer", 1),
           h.dropped("sim", "replay", 1))


def test_outsider_robot_states_change_nothing_and_replays_are_rejected(secure_sim):
    h = secure_sim
    topic = "/mobile_1/state"
    h.wait(h.world("mobile_1 at its start", lambda w: h.mobile_1() is not None))
    before = h.mobile_1()
    takeover = [(7, 0), (6, 0), (5, 0)]
    # 1. unsigned, 2. signed with another robot's key, 3. signed as mobile_1 with a key that
    # is not the registry's, 4. a genuine signature over a message changed afterwards
    h.wait(predicate("the simulator's drop counters", lambda: "sim" in h.drops))

    def rejected(msg, reason: str) -> None:
        before = h.count("sim", reason)
        h.publish_once(RobotState, topic, msg, STATE_QOS)
        h.wait(h.dropped("sim", reason, before + 1))

    rejected(state(2**32 - 1, takeover), "unsigned")
    rejected(h.keystore.load_signer("forklift_1").sign(state(2**32 - 1, takeover), topic),
             "wrong_signer")
    impostor = auth.Signer("mobile_1", auth.generate_key(), 1)
    rejected(impostor.sign(state(2**32 - 1, takeover), topic), "bad_signature")
    tampered = h.robot.sign(state(5, [(7, 0), (7, 1)]), topic)
    tampered.plan_revision = 2**32 - 1
    rejected(tampered, "bad_signature")
    h.step()
    h.wait(h.world("a step after the forgeries", lambda w: w.step >= 1))
    after = h.mobile_1()
    assert after.plan_revision == before.plan_revision
    assert (after.cell.x, after.cell.y) == (before.cell.x, before.cell.y) == (7, 0)

    # the genuine robot's signed state is taken ...
    first = h.robot.sign(state(1, [(7, 0), (7, 1)]), topic)
    h.publish_once(RobotState, topic, first, STATE_QOS)
    h.wait(h.world("genuine revision 1 adopted", lambda w: h.mobile_1().plan_revision == 1))
    second = h.robot.sign(state(2, [(7, 0), (7, 1), (7, 2)]), topic)
    h.publish_once(RobotState, topic, second, STATE_QOS)
    h.wait(h.world("genuine revision 2 adopted", lambda w: h.mobile_1().plan_revision == 2))
    # ... and a recorded genuine message re-sent later is not
    rejected(first, "replay")
    assert h.mobile_1().plan_revision == 2 and len(h.mobile_1().plan) == 3
    assert h.drops["sim"]["accepted"] >= 2, h.drops


def test_detector_ignores_forged_world_state_and_signs_its_conflict(secure_sim):
    h = secure_sim
    assert h.call(h.control, h.control_request(Control.Request.RESET, h.operator)).success
    h.wait(h.world("step 0", lambda w: w.step == 0))
    # an outsider's world state puts mobile_1 somewhere else: the detector drops it
    fake = WorldState(step=99, map_name="fake",
                      robots=[RobotState(robot_id="mobile_1", cell=GridCell(x=0, y=0))])
    h.wait(predicate("the detector's drop counters", lambda: "detector" in h.drops))
    before = h.count("detector", "unsigned")
    h.publish_until(WorldState, names.WORLD_STATE, fake, WORLD_QOS,
                    h.dropped("detector", "unsigned", before + 1))
    forged = h.robot.sign(WorldState(step=98, robots=list(fake.robots)), names.WORLD_STATE)
    h.publish_until(WorldState, names.WORLD_STATE, forged, WORLD_QOS,
                    h.dropped("detector", "wrong_signer", 1))

    # the genuine path: a signed plan into the pallet, signed steps, a signed conflict
    h.wait(publishers("/mobile_1/conflicts"), subscribers("/mobile_1/camera/image_raw"))
    plan = h.robot.sign(state(7, [(7, y) for y in range(0, 7)]), "/mobile_1/state")
    h.publish_once(RobotState, "/mobile_1/state", plan, STATE_QOS)
    h.wait(h.world("revision 7 adopted", lambda w: h.mobile_1().plan_revision == 7))
    deadline = time.monotonic() + 120.0
    while not h.conflicts and time.monotonic() < deadline:
        step = h.step()
        h.wait(h.world(f"step {step}", lambda w, s=step: w.step >= s))
        if step >= 4:
            h.wait(predicate("a conflict", lambda: h.conflicts), timeout=30.0)
    conflict = h.conflicts[0]
    assert (conflict.cell.x, conflict.cell.y) == (7, 3)
    assert conflict.auth.signer_id == auth.detector_id("mobile_1")
    assert h.verifier.verify(conflict, "/mobile_1/conflicts",
                             (auth.detector_id("mobile_1"), auth.OPERATOR_ID)).ok


def test_replayed_bag_leaves_the_live_simulator_alone(secure_sim, ros_domain, tmp_path):
    """scripts/replay_trial.sh replays on its own domain by default; replayed onto the live
    fleet's domain on purpose, a recorded genuine state is rejected as a replay."""
    from rclpy.serialization import serialize_message

    from help_common import domains
    from ros2_lite import bag

    h = secure_sim
    topic = "/mobile_1/state"
    assert h.call(h.control, h.control_request(Control.Request.RESET, h.operator)).success
    h.wait(h.world("mobile_1 back at its start", lambda w: w.step == 0 and h.mobile_1()
                   is not None and (h.mobile_1().cell.x, h.mobile_1().cell.y) == (7, 0)))
    base = h.mobile_1().plan_revision
    # live: a genuine state (recorded into the bag as it goes by), then a newer one
    recorded = h.robot.sign(state(base + 1, [(7, 0), (7, 1)]), topic)
    h.publish_once(RobotState, topic, recorded, STATE_QOS)
    h.wait(h.world("the recorded state adopted", lambda w: h.mobile_1().plan_revision
                   == base + 1))
    newer = h.robot.sign(state(base + 2, [(7, 0), (7, 1), (7, 2)]), topic)
    h.publish_once(RobotState, topic, newer, STATE_QOS)
    h.wait(h.world("the newer state adopted", lambda w: h.mobile_1().plan_revision
                   == base + 2))
    bag_dir = tmp_path / "trial_bag"
    with bag.BagRecorder(bag_dir, storage="mcap") as writer:
        writer.add_topic(topic, "help_msgs/msg/RobotState", offered_qos=[STATE_QOS])
        writer.write(topic, serialize_message(recorded), time.time_ns())
    script = Path(__file__).resolve().parents[1] / "scripts" / "replay_trial.sh"
    env = dict(h.group.env)
    h.wait(predicate("the simulator's drop counters", lambda: "sim" in h.drops))
    replays = h.count("sim", "replay")

    # 1. by default the replay goes to its own domain: the live simulator sees nothing
    if ros_domain != domains.REPLAY_DEFAULT:
        default = h.group.start("replay_default", ["bash", str(script), str(bag_dir)], env=env)
        h.wait(predicate("the default replay finished", lambda: default.poll() is not None),
               timeout=120)
        assert default.returncode == 0, default.log_tail()
        assert f"ROS_DOMAIN_ID={domains.REPLAY_DEFAULT}" in default.log_text()
        assert h.count("sim", "replay") == replays
    # 2. replayed onto the live domain on purpose: dropped as a replay, nothing changes
    live = h.group.start("replay_live", ["bash", str(script), str(bag_dir), "--domain",
                                         str(ros_domain)], env=env)
    h.wait(h.dropped("sim", "replay", replays + 1), timeout=120)
    h.wait(predicate("the live replay finished", lambda: live.poll() is not None), timeout=120)
    assert live.returncode == 0, live.log_tail()
    assert h.mobile_1().plan_revision == base + 2 and len(h.mobile_1().plan) == 3


# ---------------------------------------------------------------------- part 2: the fleet


@pytest.fixture
def quiet_domain(ros_domain):
    """A leased domain on which no other process runs nodes.

    Why: processes that do not lease their domain (a trial run started by hand with its own
    ROS_DOMAIN_ID, older tests that derive it from the pid) can share the leased one; a
    foreign planner or robot would then take part in this fleet's bidding. Checks the graph for
    foreign nodes for 3 s per candidate (discovery on localhost takes well under that).
    """
    from warehouse_testing import allocate, assert_never

    leases = []
    try:
        for candidate in [ros_domain] + [None] * 6:
            if candidate is None:
                leases.append(allocate())
                candidate = leases[-1].domain_id
            probe = TestNode(candidate, "domain_probe")
            try:
                assert_never(probe, predicate("a foreign node", lambda p=probe: [
                    n for n in p.node.get_node_names() if n != "domain_probe"]), duration=3.0)
            except AssertionError:
                continue
            finally:
                probe.close()
            yield candidate
            return
        pytest.fail("every leased domain had foreign nodes on it")
    finally:
        for lease in leases:
            lease.release()


def test_fleet_resolves_conflict_and_ignores_outsiders(quiet_domain, tmp_path):
    """The issue's "done when": planner, simulator, detector, a picker and a forklift in
    enforce mode. An outsider's unsigned or wrongly signed HelpRequest + ACCEPT, COMPLETED,
    world state and robot state change nothing (the forklift does not commit or move, the
    picker reports no completion); a replayed genuine request is rejected; the genuine fleet
    still resolves the blocked aisle."""
    from help_msgs.msg import HelpAck, HelpConfirmation, HelpRequest
    from warehouse_bringup import fleet as fleet_launch
    from warehouse_testing import EventLog, assert_never

    fleet_yaml = {
        "auth": "enforce",
        "planner": {"enabled": True},
        "simulator": {"enabled": True, "parameters": {"step_period": 0.3, "autostart": False},
                      "scenario": {"name": "security", "pallets": [
                          {"id": "blocker", "cell": [7, 4]}]}},
        "per_robot_nodes": [{"module": "warehouse_sim.detector_node",
                             "name": "conflict_detector", "parameters": {"backend": "opencv"}}],
        "defaults": {"strategy": "optimal", "llm_backend": "template", "bidding_window": 3.0,
                     "horizon": 40},
        "robots": [
            {"id": "mobile_1", "robot_type": "mobile_picker",
             "capabilities": "can navigate; cannot lift pallets", "start_cell": [7, 0],
             "tasks": ["F(shelf_d)"]},
            {"id": "forklift_1", "robot_type": "forklift",
             "capabilities": "can navigate; can lift pallets", "start_cell": [0, 8],
             "tasks": ["F(staging_west)"]},
        ],
    }
    from warehouse_testing import ros_env

    fleet = fleet_launch.fleet_from_dict(fleet_yaml, "security-test")
    keys = tmp_path / "keys"
    env = dict(ros_env(quiet_domain), **fleet_launch.security_env(fleet, keystore_dir=keys))
    group = ProcessGroup(tmp_path / "logs", env)
    # the observer subscribes before the fleet starts: the protocol's events are volatile, and
    # on a loaded machine the genuine round may commit before a late observer has matched
    tn = TestNode(quiet_domain, "security_fleet_test")
    events = EventLog(tn.node, ROBOTS)
    node = tn.node
    acks: list[HelpAck] = []
    offers: list = []
    requests: list[HelpRequest] = []
    worlds: list[WorldState] = []
    drops: dict[str, dict] = {}
    from help_common.qos import PROTOCOL_QOS
    from help_msgs.msg import HelpOffer

    node.create_subscription(HelpAck, "/mobile_1/help/acks", acks.append, PROTOCOL_QOS)
    node.create_subscription(HelpOffer, "/mobile_1/help/offers", offers.append, PROTOCOL_QOS)
    node.create_subscription(HelpRequest, names.HELP_REQUESTS, requests.append,
                             PROTOCOL_QOS)
    node.create_subscription(WorldState, names.WORLD_STATE, worlds.append, WORLD_QOS)
    node.create_subscription(
        String, f"/forklift_1/{names.ROBOT_NODE_NAME}/auth_drops",
        lambda m: drops.__setitem__("forklift_1", json.loads(m.data)), STATE_QOS)
    for spec in fleet_launch.processes(fleet, scenario_dir=str(tmp_path)):
        group.start(spec.name, list(spec.argv))
    try:
        node = tn.node
        procs = list(group)
        store = Keystore(keys)
        wait_for(tn, publishers("/mobile_1/state"), publishers("/forklift_1/state"),
                 subscribers(names.HELP_REQUESTS, 2), timeout=120, processes=procs)
        # the outsider: a request "from mobile_1" and an ACCEPT "from mobile_1" to forklift_1
        req = HelpRequest(request_id="mobile_1-forged", requester_id="mobile_1",
                          conflict_cell=GridCell(x=7, y=4), required_capabilities=["lift pallets"],
                          bidding_window=1.0)
        accept = HelpConfirmation(request_id="mobile_1-forged", requester_id="mobile_1",
                                  helper_id="forklift_1", decision=HelpConfirmation.ACCEPT)
        completed = HelpAck(request_id="mobile_1-forged", helper_id="forklift_1",
                            requester_id="mobile_1", result=HelpAck.COMPLETED)
        wrong = store.load_signer("forklift_1")
        outsider = [
            (HelpRequest, names.HELP_REQUESTS, req),
            (HelpConfirmation, "/forklift_1/help/confirmations", accept),
            (HelpRequest, names.HELP_REQUESTS, wrong.sign(req, names.HELP_REQUESTS)),
            (HelpConfirmation, "/forklift_1/help/confirmations",
             wrong.sign(accept, "/forklift_1/help/confirmations")),
            (HelpAck, "/mobile_1/help/acks", completed),
            (RobotState, "/forklift_1/state", RobotState(robot_id="forklift_1",
                                                         plan_revision=2**32 - 1)),
            (WorldState, names.WORLD_STATE, WorldState(step=1000)),
        ]
        sent: list[tuple[object, object]] = []
        for msg_type, topic, msg in outsider:
            pub = node.create_publisher(msg_type, topic, STATE_QOS if msg_type in (
                RobotState, WorldState) else PROTOCOL_QOS)
            wait_for(tn, predicate(f"a reader of {topic}", lambda p=pub: p.get_subscription_count()
                                   > 0), timeout=60, processes=procs)
            pub.publish(msg)
            sent.append((pub, msg))
        # the genuine fleet: mobile_1 meets the pallet, asks, forklift_1 commits and clears.
        # The simulator starts paused and is resumed (signed, by the operator) once this
        # observer is matched with every robot's event stream: events are volatile.
        wait_for(tn, predicate("the observer matched with the robots' events", lambda: all(
            sub.get_publisher_count() >= 1 for sub in events.subscriptions)),
            timeout=120, processes=procs)
        control = node.create_client(Control, names.SIM_CONTROL)
        wait_for(tn, services(names.SIM_CONTROL), timeout=60, processes=procs)
        resume = store.load_signer(auth.OPERATOR_ID).sign(
            Control.Request(command=Control.Request.RESUME), names.SIM_CONTROL)
        answer = control.call_async(resume)
        wait_for(tn, predicate("the simulator resumed", answer.done), timeout=30,
                 processes=procs)
        assert answer.result().success, answer.result().message
        took = wait_for(tn, events.has("mobile_1", "committed", helper_id="forklift_1"),
                        timeout=180, processes=procs)
        wait_for(tn, events.has("mobile_1", "completed"), timeout=240, processes=procs)
        genuine_ids = {r.request_id for r in requests if r.auth.signer_id == "mobile_1"}
        committed = [a for a in acks if a.result == HelpAck.COMMITTED]
        assert committed and {a.request_id for a in committed} <= genuine_ids
        assert {e["request_id"] for e in events.find("mobile_1", "completed")} <= genuine_ids
        # no robot answered, committed to or completed the outsider's request: the only
        # messages about it on the wire are the outsider's own (unsigned or wrongly signed)
        answered = [m for m in [*acks, *offers] if m.request_id == "mobile_1-forged"
                    and m.auth.signer_id in ROBOTS]
        assert not answered, answered
        assert not events.find(request_id="mobile_1-forged")
        assert all(r.plan_revision != 2**32 - 1 for w in worlds[-1:] for r in w.robots)
        # the forklift counted the outsider's messages ...
        # (sent again each second until counted: a matched writer does not prove that the
        # robot's reader has matched it yet, and a volatile message sent before that is lost;
        # a second copy of an outsider's message is dropped like the first)
        wait_for(tn, republishing(predicate(
            "forklift_1 dropped the unsigned and wrongly signed ones",
            lambda: {"unsigned", "wrong_signer"} <= set(
                drops.get("forklift_1", {}).get("by_reason", {}))), sent),
                 timeout=60, processes=procs)
        # ... and a replayed genuine request is rejected
        genuine = next(r for r in requests if r.auth.signer_id == "mobile_1")
        pub = node.create_publisher(HelpRequest, names.HELP_REQUESTS, PROTOCOL_QOS)
        wait_for(tn, predicate("readers of the replay", lambda: pub.get_subscription_count()
                               >= 2), timeout=30, processes=procs)
        wait_for(tn, republishing(predicate(
            "forklift_1 dropped the replay", lambda: drops.get("forklift_1", {}).get(
                "by_reason", {}).get("replay", 0) >= 1), [(pub, genuine)]),
                 timeout=60, processes=procs)
        # the robot's unsigned reset service is off in enforce mode
        from std_srvs.srv import Trigger

        reset = node.create_client(Trigger, f"/forklift_1/{names.ROBOT_NODE_NAME}/reset")
        wait_for(tn, services(reset.srv_name), timeout=30, processes=procs)
        future = reset.call_async(Trigger.Request())
        wait_for(tn, predicate("the reset's answer", future.done), timeout=30, processes=procs)
        assert not future.result().success and "enforce" in future.result().message
        assert_never(tn, predicate("a robot acting on the forged request", lambda: any(
            m.request_id == "mobile_1-forged" and m.auth.signer_id in ROBOTS
            for m in [*acks, *offers]) or events.find(request_id="mobile_1-forged")),
                     duration=max(took, 5.0))
    finally:
        tn.close()
        group.stop()
    group.assert_healthy()

