"""End-to-end help protocol over DDS: a planner node and five robot nodes, each its own process.

One fleet per module (start-up dominates the cost); every round resets the robots through
``~/reset`` and reconfigures them with set_parameters, as the Experiment-2 trial runner does.
The robots run with the test flag (WAREHOUSE_HELP_TEST_FAULTS=1), so faults are injected over
their ``~/test_faults`` topic; nothing waits a fixed time: every step waits for the event or
message it needs, with a deadline. No robot may ever report a ``callback_error``.

Fleet on the default 15x10 map, a pallet reported at x_c = (7, 4) in aisle 2:

* mobile_1 (requester): picker at (7, 3), cannot lift;
* mobile_2: picker, cannot lift -> must decline (and is the second requester of the
  two-conflicts round);
* forklift_1/2/3: can lift, different cells and own tasks -> offers priced by their MILP plans.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from help_agent import planning
from help_agent.protocol import Offer, rank_offers  # noqa: E402
from help_common import names  # noqa: E402
from help_msgs.msg import (  # noqa: E402
    Conflict,
    GridCell,
    HelpAck,
    HelpConfirmation,
    HelpOffer,
    HelpRequest,
    WorldState,
)
from help_msgs.srv import PlanPath  # noqa: E402
from stl_planner import planner as stl_plan  # noqa: E402
from stl_planner.gridmap import GridMap, default_map_path  # noqa: E402
from warehouse_experiments.harness.fleet_client import FleetClient  # noqa: E402
from warehouse_testing import predicate, republishing  # noqa: E402

X_C = (7, 4)
HORIZON = 35
REQUESTER = "mobile_1"
ROBOTS: dict[str, dict] = {
    "mobile_1": {"robot_type": "mobile_picker", "start_cell": [7, 3],
                 "capabilities": "can navigate; cannot lift pallets"},
    "mobile_2": {"robot_type": "mobile_picker", "start_cell": [10, 6],
                 "capabilities": "can navigate; cannot lift pallets"},
    # cost (tau_help + tau_new) and distance to x_c: forklift_1 17 / 5 (optimal),
    # forklift_2 30 / 8 (made the first to answer in the `first` round), forklift_3 24 / 4
    # (closest)
    "forklift_1": {"robot_type": "forklift", "start_cell": [7, 9],
                   "capabilities": "can navigate; can lift pallets",
                   "tasks": ["F(staging_east)"]},
    "forklift_2": {"robot_type": "forklift", "start_cell": [12, 1],
                   "capabilities": "can navigate; can lift pallets", "tasks": ["F(dock_east)"]},
    "forklift_3": {"robot_type": "forklift", "start_cell": [7, 8],
                   "capabilities": "can navigate; can lift pallets", "tasks": ["F(dock_east)"]},
}
HELPERS = [r for r in ROBOTS if r.startswith("forklift")]
# the window closes early once every live robot answered; the long deadline only matters on a
# machine so loaded that a planner answer takes longer than that
COMMON = {"bidding_window": 60.0, "ack_timeout": 0.5, "ack_backoff": 1.5, "max_ack_wait": 1.5,
          "max_resends": 3, "max_attempts": 1, "horizon": HORIZON, "planner_timeout": 90.0,
          "plan_time_limit": 30.0}   # the planner's limit (help_common.constants)


def _ros_value(value) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(f'"{v}"' if isinstance(v, str) else str(v) for v in value) + "]"
    return str(value)


class Fleet:
    def __init__(self, tmp: Path, domain_id: int) -> None:
        self.domain_id = domain_id       # leased (warehouse_testing): no other test or fleet
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
                        WAREHOUSE_HELP_TEST_FAULTS="1")
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.start("planner", [sys.executable, "-m", "stl_planner.planner_node", "--ros-args",
                               "-r", f"__ns:=/{names.PLANNER_NAMESPACE}"])
        for robot, params in ROBOTS.items():
            self.start_robot(robot, {**COMMON, **params})
        self.obs = FleetClient(ROBOTS, domain_id=self.domain_id, node_name="protocol_test")
        self.fault_pubs = {r: self.obs.node.create_publisher(
            String, f"/{r}/{names.ROBOT_NODE_NAME}/test_faults", 10) for r in ROBOTS}

    def alive(self) -> list[str]:
        return [r for r in ROBOTS if self.procs[r].poll() is None]

    def faults(self, robot: str, **values) -> None:
        """Inject test faults into ``robot`` and wait until it reports them.

        The fault topic is volatile and our writer's match does not prove the robot's reader
        matched it back, so the faults are sent again each second until the robot reports
        them (setting a fault twice is the same as once).
        """
        obs = self.obs
        before = len(obs.robot_events(robot, "test_faults"))
        applied = republishing(
            predicate(f"{robot} to apply {values}",
                      lambda: len(obs.robot_events(robot, "test_faults")) > before),
            [(self.fault_pubs[robot], String(data=json.dumps(values)))])
        obs.wait_for(lambda: applied.check(None)[0], 30, applied.what)

    def reset_live(self) -> None:
        """``reset_all`` restricted to the robots still running."""
        obs = self.obs
        since = time.monotonic()
        obs.reset(self.alive(), timeout=60)
        obs.wait_ready(self.alive(), since=since, timeout=60)
        obs.clear()

    def callback_errors(self) -> list[dict]:
        with self.obs.lock:
            return [e for e in self.obs.events if e.get("event") == "callback_error"]

    def start(self, name: str, argv: list[str]) -> None:
        log = self.tmp / f"{name}.log"
        self.logs[name] = log
        self.procs[name] = subprocess.Popen(argv, env=self.env, stdout=log.open("w"),
                                            stderr=subprocess.STDOUT)

    def start_robot(self, robot: str, params: dict) -> None:
        argv = [sys.executable, "-m", "help_agent.robot_node", "--ros-args",
                "-r", f"__ns:=/{robot}"]
        for key, value in params.items():
            argv += ["-p", f"{key}:={_ros_value(value)}"]
        self.start(robot, argv)

    def tail(self) -> str:
        out = []
        for name, log in self.logs.items():
            text = log.read_text() if log.exists() else ""
            out.append(f"--- {name}\n" + "\n".join(text.splitlines()[-15:]))
        return "\n".join(out)

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(2)
        deadline = time.monotonic() + 10
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
        self.obs.close()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory, ros_domain):
    f = Fleet(tmp_path_factory.mktemp("help_fleet"), ros_domain)
    try:
        f.obs.wait_for_robots(timeout=90)
        planner = f.obs.node.create_client(PlanPath, names.PLANNER_SERVICE)
        assert planner.wait_for_service(timeout_sec=60), "the planner node did not come up"
        _wait_for_peers(f.obs, ROBOTS)   # each robot sees all others (early window close)
        yield f
        assert f.callback_errors() == [], "a callback raised: a bug"
    except BaseException:
        print(f.tail())
        raise
    finally:
        f.stop()


@pytest.fixture(scope="module")
def expected():
    """What stl_planner computes for each capable helper (the offers must match it)."""
    grid = GridMap.load(default_map_path())
    out, sites = {}, {}
    for robot in HELPERS:
        params = ROBOTS[robot]
        start = tuple(params["start_cell"])
        site = sites[robot] = planning.help_site(grid, X_C, helper_cell=start)
        result = stl_plan.plan(grid, start, planning.planner_spec(params.get("tasks", [])),
                               help_spec=site.canonical_stl, horizon=HORIZON,
                               extra_regions=planning.site_regions(site))
        assert result.status == "optimal", result.message
        out[robot] = result
    return {"grid": grid, "sites": sites, "plans": out}


def _wait_for_peers(obs, robots) -> None:
    """Until every robot sees every other one in its graph view.

    Events are volatile, so a ``peers`` event sent before this client subscribed is lost: a
    reset makes each robot report its current view (``reset`` carries ``peers``), and later
    changes come as ``peers`` events."""
    obs.reset(list(robots), timeout=60)

    def settled() -> bool:
        for robot in robots:
            seen = [e for e in obs.robot_events(robot) if e.get("event") in ("reset", "peers")]
            view = seen[-1].get("peers", seen[-1].get("live")) if seen else None
            if view is None or set(view) != set(robots) - {robot}:
                return False
        return True

    obs.wait_for(settled, 60, "every robot to see the whole fleet")


def _offers_as_protocol(answers: dict[str, HelpOffer], arrival: list[str]) -> list[Offer]:
    return [Offer(o.helper_id, o.can_help, o.tau_help, o.tau_new,
                  (o.helper_cell.x, o.helper_cell.y), o.distance_to_conflict, o.request_id,
                  arrival=arrival.index(o.helper_id)) for o in answers.values()]


def _round(fleet, strategy: str, conflict_id: str):
    obs = fleet.obs
    obs.reset_all()
    obs.set_params(REQUESTER, strategy=strategy)
    obs.raise_conflict(REQUESTER, conflict_id, X_C)
    request = obs.request_of(REQUESTER)
    rid = request.request_id
    ack = obs.committed(rid)
    obs.wait_for(lambda: len(obs.answers(rid)) == len(ROBOTS) - 1, 30, "every answer")
    return request, ack, obs.answers(rid), obs.arrival_order(rid)


def _check_round(fleet, expected, strategy, request, ack, answers, arrival):
    obs = fleet.obs
    rid = request.request_id
    assert request.conflict_cell.x == X_C[0] and request.conflict_cell.y == X_C[1]
    assert "lift pallets" in request.required_capabilities
    # the non-capable robot declines with a reason
    assert not answers["mobile_2"].can_help and "lift" in answers["mobile_2"].decline_reason
    # every capable robot offers exactly what stl_planner computes for it
    for robot in HELPERS:
        offer, plan = answers[robot], expected["plans"][robot]
        assert offer.can_help, offer.decline_reason
        assert (offer.tau_help, offer.tau_new) == (plan.tau_help, plan.tau_new), robot
        assert offer.orig_makespan == plan.orig_makespan and offer.stl_source == "template"
        assert offer.help_stl == expected["sites"][robot].canonical_stl
        assert [(c.x, c.y) for c in offer.plan] == [tuple(c) for c in plan.path]
    # the requester accepts exactly the best under the strategy and rejects the rest
    ranked = rank_offers(_offers_as_protocol(answers, arrival), strategy, X_C,
                         distance=expected["grid"].distance)
    winner = ranked[0].helper_id
    assert ack.helper_id == winner
    accepts = [c for c in obs.confs(rid) if c.decision == HelpConfirmation.ACCEPT]
    assert {c.helper_id for c in accepts} == {winner} and accepts[0].strategy == strategy
    obs.wait_for(lambda: {c.helper_id for c in obs.confs(rid)
                          if c.decision == HelpConfirmation.REJECT} == set(HELPERS) - {winner},
                 10, "REJECTs to the other offerers")
    # the winner shows the adopted plan in its state
    state = obs.wait_for(lambda: obs.states[winner] if obs.states[winner].busy else None, 10,
                         f"{winner} busy")
    assert state.status == "helping" and state.current_request_id == rid
    assert [(c.x, c.y) for c in state.plan] == [(c.x, c.y) for c in answers[winner].plan]
    assert any((state.plan[i].x, state.plan[i].y) == X_C for i in state.pick_steps)
    assert all(not obs.states[r].busy for r in HELPERS if r != winner)
    return winner


def test_optimal_awards_the_argmin_and_the_winner_adopts_its_plan(fleet, expected):
    request, ack, answers, arrival = _round(fleet, "optimal", "c-optimal")
    winner = _check_round(fleet, expected, "optimal", request, ack, answers, arrival)
    costs = {r: expected["plans"][r].tau_help + expected["plans"][r].tau_new for r in HELPERS}
    assert winner == min(sorted(costs), key=costs.get) == "forklift_1"   # the set-up differs
    assert fleet.obs.states[REQUESTER].status == "blocked"
    assert any(e.get("event") == "request" and e.get("expected") == sorted(set(ROBOTS) -
               {REQUESTER}) for e in fleet.obs.robot_events(REQUESTER))


def test_closest_awards_the_nearest_helper(fleet, expected):
    request, ack, answers, arrival = _round(fleet, "closest", "c-closest")
    winner = _check_round(fleet, expected, "closest", request, ack, answers, arrival)
    dist = {r: expected["grid"].distance(tuple(ROBOTS[r]["start_cell"]), X_C) for r in HELPERS}
    assert winner == min(sorted(dist), key=dist.get) == "forklift_3"     # not the optimal one


def test_first_awards_the_first_feasible_offer(fleet, expected):
    """The arrival order is produced by gating: every forklift holds its offer until the test
    releases it, in an order that is neither the optimal nor the closest one."""
    obs = fleet.obs
    order = ["forklift_2", "forklift_3", "forklift_1"]
    obs.reset_all()
    for robot in HELPERS:
        fleet.faults(robot, hold_offers=True)
    try:
        obs.set_params(REQUESTER, strategy="first")
        obs.raise_conflict(REQUESTER, "c-first", X_C)
        rid = obs.request_of(REQUESTER).request_id
        obs.wait_for(lambda: all(any(e.get("request_id") == rid
                                     for e in obs.robot_events(r, "test_offer_held"))
                                 for r in HELPERS), 60, "every forklift to hold its offer")
        for robot in order:
            fleet.faults(robot, hold_offers=False)
            obs.wait_for(lambda robot=robot: robot in obs.answers(rid), 10, f"{robot}'s offer")
    finally:
        for robot in HELPERS:
            fleet.faults(robot, hold_offers=False)
    request = obs.request_of(REQUESTER)
    ack = obs.committed(rid)
    obs.wait_for(lambda: len(obs.answers(rid)) == len(ROBOTS) - 1, 30, "every answer")
    answers, arrival = obs.answers(rid), obs.arrival_order(rid)
    assert [a for a in arrival if a in HELPERS] == order
    winner = _check_round(fleet, expected, "first", request, ack, answers, arrival)
    assert winner == "forklift_2"


def test_duplicate_request_is_ignored(fleet, expected):
    obs = fleet.obs
    request, ack, answers, _ = _round(fleet, "optimal", "c-duplicate")
    count = len(obs.answers(request.request_id))
    with obs.lock:
        n_offers = len([o for _, o in obs.offers if o.request_id == request.request_id])
    obs.request_pub.publish(request)                    # the very same request again
    obs.wait_for(lambda: sum(1 for e in obs.events if e.get("event") == "ignored"
                             and e.get("what") == "duplicate request"
                             and e.get("request_id") == request.request_id) >= len(ROBOTS) - 1,
                 10, "every robot to ignore the duplicate")
    # a robot that took the duplicate for new would have logged a second request_received in
    # the same callback, before planning any second answer
    for robot in ROBOTS:
        if robot != REQUESTER:
            received = [e for e in obs.robot_events(robot, "request_received")
                        if e.get("request_id") == request.request_id]
            assert len(received) == 1, (robot, received)
    with obs.lock:
        assert len([o for _, o in obs.offers if o.request_id == request.request_id]) == n_offers
    assert len(obs.answers(request.request_id)) == count
    assert len(obs.acks_of(request.request_id, HelpAck.COMMITTED)) == 1


def test_lost_confirmation_is_resent_until_acknowledged(fleet, expected):
    obs = fleet.obs
    costs = {r: expected["plans"][r].tau_help + expected["plans"][r].tau_new for r in HELPERS}
    winner = min(sorted(costs), key=costs.get)
    obs.reset_all()
    fleet.faults(winner, drop_confirmations=1)
    obs.set_params(REQUESTER, strategy="optimal")
    obs.raise_conflict(REQUESTER, "c-lost", X_C)
    rid = obs.request_of(REQUESTER).request_id
    ack = obs.committed(rid)
    assert ack.helper_id == winner
    accepts = [c for c in obs.confs(rid, winner) if c.decision == HelpConfirmation.ACCEPT]
    assert [c.sequence for c in accepts][:2] == [0, 1]  # the first was dropped, then re-sent
    assert ack.sequence >= 1                            # the ack answers a re-send
    assert obs.robot_events(winner, "test_dropped_confirmation")
    fleet.faults(winner, drop_confirmations=0)


def test_two_conflicts_at_once_never_commit_a_robot_twice(fleet, expected):
    obs = fleet.obs
    obs.reset_all()
    obs.set_params(REQUESTER, strategy="optimal")
    obs.set_params("mobile_2", strategy="optimal")
    obs.raise_conflict(REQUESTER, "c-twin-a", X_C)
    obs.raise_conflict("mobile_2", "c-twin-b", (10, 7))     # mobile_2 waits at (10, 6)
    rid_a = obs.request_of(REQUESTER).request_id
    rid_b = obs.request_of("mobile_2").request_id
    ack_a, ack_b = obs.committed(rid_a), obs.committed(rid_b)
    assert ack_a.helper_id != ack_b.helper_id
    # every ACCEPT sent so far has been answered (late REFUSED/COMMITTED acks are in)
    def all_answered() -> bool:
        accepts = {(c.request_id, c.helper_id, c.sequence) for _, c in obs.confirmations
                   if c.decision == HelpConfirmation.ACCEPT}
        answered = {(a.request_id, a.helper_id, a.sequence) for _, a in obs.acks}
        return accepts <= answered

    obs.wait_for(all_answered, 20, "an ack to every ACCEPT")
    with obs.lock:
        committed = [(a.helper_id, a.request_id) for _, a in obs.acks
                     if a.result == HelpAck.COMMITTED]
    helpers = [h for h, _ in committed]
    assert len(helpers) == len(set(helpers)) == 2, committed
    states = {r: obs.states[r] for r in HELPERS}
    busy = {r: s.current_request_id for r, s in states.items() if s.busy}
    assert busy == {ack_a.helper_id: rid_a, ack_b.helper_id: rid_b}
    # forklift_1 is the best offer for both requests (17 and 11): one requester must have been
    # turned away by it (REFUSED to its ACCEPT, or a "busy" decline) and served by another
    assert "forklift_1" in (ack_a.helper_id, ack_b.helper_id)
    other = rid_b if ack_a.helper_id == "forklift_1" else rid_a
    refused = [a for a in obs.acks_of(other, HelpAck.REFUSED) if a.helper_id == "forklift_1"]
    busy = not obs.answers(other)["forklift_1"].can_help
    assert refused or busy
    if refused:
        assert "already committed" in refused[0].reason
    # the requesters, blocked themselves, declined each other's request
    assert not obs.answers(rid_a)["mobile_2"].can_help
    assert not obs.answers(rid_b)["mobile_1"].can_help


def test_malformed_flood_kills_no_robot(fleet, expected):
    """The two observations of issue #11 and a flood of malformed messages on every protocol
    topic: every robot drops and counts them, stays up, and still serves a request."""
    obs = fleet.obs
    obs.reset_all()
    node = obs.node
    req_pub = node.create_publisher(HelpRequest, names.HELP_REQUESTS, 50)
    conf_pub = node.create_publisher(
        HelpConfirmation, names.robot_topic("forklift_1", names.CONFIRMATIONS), 50)
    offer_pub = node.create_publisher(HelpOffer, names.robot_topic(REQUESTER, names.OFFERS), 50)
    ack_pub = node.create_publisher(HelpAck, names.robot_topic(REQUESTER, names.ACKS), 50)
    conflict_pub = node.create_publisher(
        Conflict, names.robot_topic("forklift_2", names.CONFLICTS), 10)
    world_pub = node.create_publisher(WorldState, names.WORLD_STATE, 10)
    pubs = [req_pub, conf_pub, offer_pub, ack_pub, conflict_pub]
    obs.wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs), 20,
                 "the robots to subscribe the flood's topics")

    def reported(robot: str, words: str, publish) -> None:
        """Publish (again, under a fresh sender id) until ``robot`` reports the drop: the
        first messages after matching may still be lost to discovery."""
        tries = iter(range(1000))

        def seen() -> bool:
            if any(words in e["reason"] for e in obs.robot_events(robot, "dropped")):
                return True
            publish(next(tries))
            return False

        obs.wait_for(seen, 30, f"{robot} to drop a message with {words!r}")

    # the two observations of the issue: a requester id that is no name segment (it killed
    # both pickers), a confirmation with decision 0 (it killed forklift_1)
    reported("mobile_2", "not a valid id", lambda i: req_pub.publish(
        HelpRequest(request_id=f"r-{i}", requester_id="x/y")))
    reported("forklift_1", "decision", lambda i: conf_pub.publish(HelpConfirmation(
        request_id="r-1", requester_id=REQUESTER, helper_id=f"probe_{i}")))
    for i in range(60):
        req_pub.publish(HelpRequest(request_id=f"flood-{i}", requester_id="mobile_9",
                                    conflict_cell=GridCell(x=10**6, y=-5)))
        conf_pub.publish(HelpConfirmation(request_id="r-1", requester_id=REQUESTER,
                                          helper_id="forklift_1", decision=1,
                                          sequence=2**32 - 1))
        offer_pub.publish(HelpOffer(request_id="r-1", helper_id="forklift_9", can_help=True,
                                    tau_help=-100, helper_cell=GridCell(x=1, y=1)))
        ack_pub.publish(HelpAck(request_id="r-1", helper_id="forklift_1",
                                requester_id=REQUESTER, result=99))
        conflict_pub.publish(Conflict(conflict_id="c/../x", cell=GridCell(x=3, y=3)))
        world_pub.publish(WorldState(pallets=[GridCell(x=-1, y=99)]))
    obs.wait_for(lambda: all(obs.robot_events(r, "dropped") for r in ROBOTS), 30,
                 "every robot to report dropped messages")
    assert fleet.alive() == list(ROBOTS)
    # and the fleet still works
    request, ack, answers, arrival = _round(fleet, "optimal", "c-after-flood")
    assert ack.helper_id == "forklift_1"
    assert fleet.alive() == list(ROBOTS) and fleet.callback_errors() == []
    # (the publishers stay: destroying them while the client's executor spins races in rclpy)


def test_helper_killed_after_offering_goes_to_the_next_best(fleet, expected):
    """Kills the best helper (the tests after it run without forklift_1)."""
    obs = fleet.obs
    costs = {r: expected["plans"][r].tau_help + expected["plans"][r].tau_new for r in HELPERS}
    ranked = sorted(sorted(costs), key=costs.get)
    best, runner_up = ranked[0], ranked[1]
    obs.reset_all()
    fleet.faults(best, crash_after_offer=True)
    obs.set_params(REQUESTER, strategy="optimal")
    obs.raise_conflict(REQUESTER, "c-crash", X_C)
    rid = obs.request_of(REQUESTER).request_id
    ack = obs.committed(rid, timeout=120)
    assert ack.helper_id == runner_up
    assert fleet.procs[best].wait(timeout=10) == -9
    assert obs.answers(rid)[best].can_help              # it did offer before dying
    # if it was awarded, it was cancelled after the silent re-sends
    to_dead = obs.confs(rid, best)
    if any(c.decision == HelpConfirmation.ACCEPT for c in to_dead):
        assert any(c.decision == HelpConfirmation.CANCEL for c in to_dead)
    assert any(e.get("event") in ("helper_timeout", "helper_lost")
               for e in obs.robot_events(REQUESTER))


def test_helper_killed_after_commit_leads_to_a_reauction(fleet, expected):
    """Last test of the module: SIGKILL the committed helper right after its COMMITTED ack;
    the requester re-auctions (attempt 1, the dead one excluded) and another forklift
    commits."""
    obs = fleet.obs
    assert fleet.procs["forklift_1"].poll() is not None     # killed by the previous test
    fleet.reset_live()
    obs.set_params(REQUESTER, strategy="optimal")
    obs.raise_conflict(REQUESTER, "c-kill-commit", X_C)
    rid = obs.request_of(REQUESTER).request_id
    first = obs.committed(rid)
    victim = first.helper_id
    assert victim == "forklift_3"                  # the best of forklift_2 (30), forklift_3 (24)
    fleet.procs[victim].send_signal(signal.SIGKILL)
    assert fleet.procs[victim].wait(timeout=10) == -9
    # noticed as a robot leaving the graph (or, should DDS be slower to tell, as the
    # commitment's deadline: tau_help steps of 1 s + 20 s)
    reauction = obs.wait_for(lambda: obs.robot_events(REQUESTER, "reauction"), 90,
                             "the re-auction")[0]
    assert reauction["attempt"] == 1 and victim in reauction["excluded"]
    assert any(e.get("committed") for e in obs.robot_events(REQUESTER, "helper_lost")) or \
        obs.robot_events(REQUESTER, "commitment_timeout")
    second = obs.wait_for(lambda: next((a for a in obs.acks_of(rid, HelpAck.COMMITTED)
                                        if a.helper_id != victim), None), 90,
                          "a COMMITTED ack from another forklift")
    assert second.helper_id == "forklift_2"
    retry = [m for _, m in obs.requests if m.request_id == rid and m.attempt == 1]
    assert retry, "the re-auction re-broadcasts the request with attempt 1"
    offers = [o for _, o in obs.offers if o.request_id == rid and o.attempt == 1]
    assert {o.helper_id for o in offers} == {"forklift_2", "mobile_2"}
    state = obs.wait_for(lambda: obs.states["forklift_2"] if obs.states["forklift_2"].busy
                         else None, 10, "forklift_2 busy")
    assert state.current_request_id == rid
    assert obs.states[REQUESTER].status == "blocked"
