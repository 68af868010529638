"""Robots distrust what a planner or a peer tells them (issue #27 point 5), on the plain core:
real planner answers pass, a lying planner's plans are never adopted or offered, a lying (but
genuine) robot's offer is never awarded. Fake clock, agents wired in memory, no ROS."""

from __future__ import annotations

from collections.abc import Callable

from help_agent import plan_check
from help_agent.protocol import Phase, SessionConfig
from help_agent.reasoning import make_reasoner
from help_agent.robot_agent import (
    AckIn,
    AgentConfig,
    CallPlanner,
    ConfirmationIn,
    ConflictIn,
    Log,
    PeerState,
    PlanOutcome,
    Publish,
    RequestIn,
    RobotAgent,
    Think,
)
from help_common.constants import AckResult, Decision
from help_common.types import Offer
from stl_planner import planner
from stl_planner.gridmap import GridMap, default_map_path

GRID = GridMap.load(default_map_path())
X_C = (7, 4)
SESSION = SessionConfig(bidding_window=5.0, ack_timeout=0.5, max_ack_wait=2.0, max_resends=3)
LIFTS = "can navigate; can lift pallets"
CANNOT_LIFT = "can navigate; cannot lift pallets"
ROBOTS = {
    "mobile_1": dict(robot_type="mobile_picker", start_cell=(7, 3), capabilities=CANNOT_LIFT,
                     tasks=("F(dock_west)",)),
    "forklift_1": dict(robot_type="forklift", start_cell=(7, 9), capabilities=LIFTS),
    "mobile_2": dict(robot_type="mobile_picker", start_cell=(3, 9), capabilities=CANNOT_LIFT),
}
Planner = Callable[[CallPlanner], PlanOutcome]


def real_planner(call: CallPlanner) -> PlanOutcome:
    """The project's planner, answering as the planner node does."""
    r = planner.plan(GRID, call.start, call.spec, help_spec=call.help_spec or None,
                     extra_regions=call.regions or None, horizon=40)
    return PlanOutcome(r.status, r.message, list(r.path), r.makespan or 0,
                       r.orig_makespan or 0, r.tau_help or 0, r.tau_new or 0, r.solve_seconds,
                       orig_path=list(r.orig_path or []))


def one_cell_planner(call: CallPlanner) -> PlanOutcome:
    """The red team's second server on /planner/plan_path: 1-cell plans, tau 0/0."""
    start = tuple(call.start)
    return PlanOutcome("optimal", "", [start], 0, 0, 0, 0, 0.0, orig_path=[start])


class Fleet:
    """Agents wired by an in-memory bus; each robot's planner calls go to ``planners``."""

    def __init__(self, planners: dict[str, Planner] | None = None, robots=ROBOTS) -> None:
        self.now = 0.0
        self.planners = planners or {}
        self.agents = {rid: RobotAgent(AgentConfig(robot_id=rid, session=SESSION, **p), GRID,
                                       make_reasoner("template"), now=0.0, nonce="n")
                       for rid, p in robots.items()}
        self.events: list[dict] = []
        self.published: list[tuple[str, Publish]] = []
        self.mute: set[str] = set()       # robots that get no requests (a liar speaks for them)
        for rid, agent in self.agents.items():
            self.run(rid, agent.start(self.now))
        for rid, agent in self.agents.items():
            self.run(rid, agent.on_peers(list(self.agents), self.now))

    def run(self, rid: str, effects: list) -> None:
        queue = [(rid, e) for e in effects]
        while queue:
            src, effect = queue.pop(0)
            agent = self.agents[src]
            more: list = []
            if isinstance(effect, Log):
                self.events.append({"robot": src, "event": effect.kind, **effect.data})
            elif isinstance(effect, Think):
                more = [(src, agent.on_thought(effect.token, effect.work(), "", self.now))]
            elif isinstance(effect, CallPlanner):
                plan = self.planners.get(src, real_planner)(effect)
                more = [(src, agent.on_planner(effect.token, plan, "", self.now))]
            elif isinstance(effect, Publish):
                self.published.append((src, effect))
                more = list(self.deliver(src, effect))
            queue += [(dst, e) for dst, effects in more for e in effects]

    def deliver(self, src: str, p: Publish):
        f = p.fields
        targets = [r for r in self.agents if r != src] if p.kind == "request" else [p.target]
        for dst in targets:
            a = self.agents[dst]
            if p.kind == "request" and dst in self.mute:
                continue
            if p.kind == "request":
                yield dst, a.on_request(RequestIn(
                    f["request_id"], f["requester_id"], f["attempt"], f["description"],
                    f["conflict_id"], f["conflict_description"], tuple(f["conflict_cell"]),
                    f["conflict_duration"], tuple(f["required_capabilities"]),
                    f["requester_capabilities"]), self.now)
            elif p.kind == "offer":
                yield dst, a.on_offer(offer_of(f), self.now)
            elif p.kind == "confirmation":
                yield dst, a.on_confirmation(ConfirmationIn(
                    f["request_id"], f["requester_id"], f["helper_id"], f["decision"],
                    f["sequence"]), self.now)
            elif p.kind == "ack":
                yield dst, a.on_ack(AckIn(f["request_id"], f["helper_id"], f["requester_id"],
                                          f["result"], f["sequence"], f["reason"]), self.now)

    def world(self, pallets=(X_C,)) -> None:
        """The simulator's view: every robot where its plan starts, with its capabilities."""
        robots = [PeerState(rid, a.cell, tuple(a.plan), 0, a.plan_revision, False,
                            a.cfg.capabilities) for rid, a in self.agents.items()]
        for rid, agent in self.agents.items():
            self.run(rid, agent.on_world(robots, list(pallets), self.now))

    def conflict(self, rid: str = "mobile_1") -> str:
        self.run(rid, self.agents[rid].on_conflict(
            ConflictIn("c1", rid, "A pallet blocks the aisle", "pallet", X_C), self.now))
        return next(p.fields["request_id"] for s, p in self.published
                    if s == rid and p.kind == "request")

    def offers(self, helper: str) -> list[dict]:
        return [p.fields for s, p in self.published if s == helper and p.kind == "offer"]

    def confs(self, decision: Decision) -> list[dict]:
        return [p.fields for _, p in self.published
                if p.kind == "confirmation" and p.fields["decision"] == int(decision)]

    def acks(self, result: AckResult) -> list[dict]:
        return [p.fields for _, p in self.published
                if p.kind == "ack" and p.fields["result"] == int(result)]

    def of(self, kind: str, robot: str | None = None) -> list[dict]:
        return [e for e in self.events
                if e["event"] == kind and (robot is None or e["robot"] == robot)]


def offer_of(f: dict) -> Offer:
    return Offer(f["helper_id"], f["can_help"], f["tau_help"], f["tau_new"],
                 tuple(f["helper_cell"]), f["distance_to_conflict"], f["request_id"],
                 decline_reason=f["decline_reason"], attempt=f["attempt"],
                 solve_seconds=f["solve_seconds"], plan=tuple(map(tuple, f["plan"])))


def lie(request_id: str, helper: str = "mobile_2", cell=(3, 9), tau=(0, 0)) -> Offer:
    return Offer(helper, True, tau[0], tau[1], cell, 0, request_id)


# ------------------------------------------------------------------ honest answers pass


def test_real_planner_answers_pass_every_check_and_the_round_completes():
    fleet = Fleet()
    picker, forklift = fleet.agents["mobile_1"], fleet.agents["forklift_1"]
    assert len(picker.plan) > 1                       # own plan adopted: F(dock_west)
    fleet.world()
    rid = fleet.conflict()
    assert fleet.offers("forklift_1")[0]["can_help"]
    assert fleet.acks(AckResult.COMMITTED) and forklift.helper.committed == rid
    assert forklift.plan[0] == (7, 9) and X_C in forklift.plan
    assert not fleet.of("plan_check_failed") and not fleet.of("offer_refused")
    assert picker.plan_checks_failed == forklift.plan_checks_failed == 0
    assert picker.offers_refused == 0
    decline = fleet.offers("mobile_2")[0]             # the honest picker declines
    assert not decline["can_help"] and "cannot lift" in decline["decline_reason"]


# ------------------------------------------------------------------ a lying planner


def test_a_one_cell_own_plan_is_not_adopted():
    fleet = Fleet({"mobile_1": one_cell_planner})
    picker = fleet.agents["mobile_1"]
    assert picker.plan == [(7, 3)] and picker.status == "idle"
    assert not [e for e in fleet.of("plan_adopted", "mobile_1") if "own tasks" in e["why"]]
    failed = fleet.of("plan_check_failed", "mobile_1")
    assert failed and failed[0]["what"] == "own tasks" and failed[0]["count"] == 1
    assert failed[0]["reason"].startswith(plan_check.PLAN_CHECK_PREFIX)
    assert "does not satisfy the own tasks" in failed[0]["reason"]
    error = fleet.of("planner_error", "mobile_1")[0]
    assert error["error"].startswith(plan_check.PLAN_CHECK_PREFIX)
    assert picker.plan_checks_failed == 1


def test_a_helper_declines_when_its_planner_answer_fails_the_check():
    fleet = Fleet({"forklift_1": one_cell_planner})
    fleet.world()
    fleet.conflict()
    offer = fleet.offers("forklift_1")[0]
    assert not offer["can_help"] and offer["plan"] == []
    assert offer["decline_reason"].startswith(
        "planner answer failed the plan check: the path does not satisfy the help task")
    assert fleet.agents["forklift_1"].plan_checks_failed == 1
    assert fleet.of("plan_check_failed", "forklift_1")[0]["what"] == "offer"
    # no other helper: the requester awards nobody
    assert not fleet.confs(Decision.ACCEPT)


def test_off_map_and_jumping_plans_are_not_offered():
    def off_map(call: CallPlanner) -> PlanOutcome:
        good = real_planner(call)
        path = list(good.path)
        path[1] = (path[1][0], -1)                      # one cell off the map
        return PlanOutcome("optimal", "", path, good.makespan, good.orig_makespan,
                           good.tau_help, good.tau_new, 0.0, orig_path=good.orig_path)

    fleet = Fleet({"forklift_1": off_map})
    fleet.world()
    fleet.conflict()
    offer = fleet.offers("forklift_1")[0]
    assert not offer["can_help"] and "is not a free cell" in offer["decline_reason"]


def test_a_replan_on_accept_that_fails_the_check_is_refused():
    calls = {"n": 0}

    def honest_then_lying(call: CallPlanner) -> PlanOutcome:
        calls["n"] += 1
        return real_planner(call) if calls["n"] == 1 else one_cell_planner(call)

    fleet = Fleet({"forklift_1": honest_then_lying})
    fleet.world()
    forklift = fleet.agents["forklift_1"]
    # the forklift moves one step before the ACCEPT arrives: it re-plans from (7, 8)
    original = forklift.on_confirmation
    moved = False

    def move_then_confirm(msg, now):
        nonlocal moved
        if not moved and msg.decision == Decision.ACCEPT:
            moved = True
            forklift.cell = (7, 8)
        return original(msg, now)

    forklift.on_confirmation = move_then_confirm
    fleet.conflict()
    refused = fleet.acks(AckResult.REFUSED)
    assert refused and refused[0]["reason"].startswith(plan_check.PLAN_CHECK_PREFIX)
    assert forklift.helper.committed is None and forklift.plan_checks_failed == 1


# ------------------------------------------------------------------ a lying robot


def test_a_lying_picker_offering_tau_zero_is_never_awarded():
    fleet = Fleet()
    fleet.mute.add("mobile_2")                        # its (genuinely signed) lie below
    fleet.world()
    picker = fleet.agents["mobile_1"]
    rid = fleet.conflict()
    session = picker.requests[rid].session
    fleet.run("mobile_1", picker.on_offer(lie(rid), fleet.now))
    refused = fleet.of("offer_refused", "mobile_1")
    assert refused and refused[0]["helper_id"] == "mobile_2"
    assert "own state says it cannot lift pallets" in refused[0]["reason"]
    assert picker.offers_refused == 1
    assert all(c["helper_id"] != "mobile_2" for c in fleet.confs(Decision.ACCEPT))
    assert session.winner == "forklift_1" and session.phase is Phase.COMMITTED


def test_a_lie_that_arrives_before_the_honest_offers_is_not_awarded():
    fleet = Fleet()
    fleet.mute.add("mobile_2")
    fleet.world()
    picker = fleet.agents["mobile_1"]
    fleet.agents["forklift_1"].faults.hold_offers = True
    rid = fleet.conflict()
    fleet.run("mobile_1", picker.on_offer(lie(rid), fleet.now))
    session = picker.requests[rid].session
    assert not session.offers["mobile_2"].can_help
    assert session.offers["mobile_2"].decline_reason.startswith(plan_check.OFFER_CHECK_PREFIX)
    assert session.phase is Phase.COLLECTING            # the forklift's offer is still awaited
    fleet.run("forklift_1", fleet.agents["forklift_1"].set_faults(hold_offers=False))
    assert fleet.confs(Decision.ACCEPT)[0]["helper_id"] == "forklift_1"


def test_an_offer_from_a_cell_the_world_never_showed_is_refused():
    fleet = Fleet()
    fleet.world()
    picker = fleet.agents["mobile_1"]
    fleet.agents["forklift_1"].faults.hold_offers = True
    rid = fleet.conflict()
    # forklift_1 (a lifter, at (7, 9)) claims to stand next to the pallet
    fleet.run("mobile_1", picker.on_offer(lie(rid, "forklift_1", (7, 5), (1, 0)), fleet.now))
    reason = picker.requests[rid].session.offers["forklift_1"].decline_reason
    assert "not where the world showed forklift_1" in reason


def test_an_understated_tau_is_refused_without_world_knowledge():
    fleet = Fleet()
    picker = fleet.agents["mobile_1"]
    fleet.agents["forklift_1"].faults.hold_offers = True
    rid = fleet.conflict()                             # no world state: cells, caps unknown
    fleet.run("mobile_1", picker.on_offer(lie(rid, "forklift_1", (7, 9), (2, 0)), fleet.now))
    reason = picker.requests[rid].session.offers["forklift_1"].decline_reason
    assert "tau_help 2 is less than the 5 steps" in reason


def test_refused_offers_are_all_counted_but_logged_once_a_minute_per_sender():
    fleet = Fleet()
    fleet.world()
    picker = fleet.agents["mobile_1"]
    rid = fleet.conflict()
    for _ in range(5):
        fleet.run("mobile_1", picker.on_offer(lie(rid), fleet.now))
    assert picker.offers_refused == 5
    assert len(fleet.of("offer_refused", "mobile_1")) == 1
    fleet.now += 61.0
    fleet.run("mobile_1", picker.on_offer(lie(rid), fleet.now))
    again = fleet.of("offer_refused", "mobile_1")
    assert len(again) == 2 and again[1]["count"] == 5 and again[1]["total"] == 6


# ------------------------------------------------------------------ the node's conversions


def test_the_wire_conversions_carry_what_the_checks_need():
    from help_agent import robot_messages
    from help_common.convert import cells_to_msgs, offer_from_msg
    from help_msgs.msg import HelpOffer, RobotState, WorldState
    from help_msgs.srv import PlanPath

    response = PlanPath.Response(status="optimal", makespan=2, orig_makespan=1, tau_help=2,
                                 tau_new=1, path=cells_to_msgs([(7, 9), (7, 8), (7, 7)]),
                                 orig_path=cells_to_msgs([(7, 9), (7, 8)]))
    assert robot_messages.plan_outcome(response).orig_path == [(7, 9), (7, 8)]
    world = WorldState(robots=[RobotState(robot_id="mobile_2", capabilities=CANNOT_LIFT)])
    robots, _ = robot_messages.world_in(world)
    assert robots[0].capabilities == CANNOT_LIFT
    offer = offer_from_msg(HelpOffer(helper_id="f", can_help=True,
                                     plan=cells_to_msgs([(1, 1), (1, 2)])), keep_payload=False)
    assert offer.plan == ((1, 1), (1, 2)) and offer.payload is None
