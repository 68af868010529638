"""The robot's behaviour on the plain core: agents wired by an in-memory bus, a fake clock and
a fake planner (no ROS, no sleeps). Every lifecycle rule of a help exchange is checked here."""

from __future__ import annotations

import pytest

from help_agent import planning
from help_agent.protocol import Phase, SessionConfig
from help_agent.reasoning import make_reasoner
from help_agent.robot_agent import (
    CLEARED_GRACE,
    MAX_CONFLICTS,
    MAX_FINISHED_SESSIONS,
    MAX_OPEN_REQUESTS,
    AckIn,
    AgentConfig,
    CallPlanner,
    ConfirmationIn,
    ConflictIn,
    Crash,
    Faults,
    Log,
    PeerState,
    PlanOutcome,
    Publish,
    RequestIn,
    RobotAgent,
    Think,
    Watch,
)
from help_common.constants import AckResult, Decision
from help_common.types import Offer
from stl_planner.gridmap import GridMap, default_map_path

X_C = (7, 4)
GRID = GridMap.load(default_map_path())
SESSION = SessionConfig(bidding_window=5.0, ack_timeout=0.5, backoff=1.5, max_ack_wait=2.0,
                        max_resends=3, max_attempts=1, step_period=1.0, commit_margin=5.0)
ROBOTS = {
    "mobile_1": dict(robot_type="mobile_picker", start_cell=(7, 3),
                     capabilities="can navigate; cannot lift pallets", tasks=("F(dock_west)",)),
    "forklift_1": dict(robot_type="forklift", start_cell=(7, 9),
                       capabilities="can navigate; can lift pallets"),
    "forklift_2": dict(robot_type="forklift", start_cell=(12, 1),
                       capabilities="can navigate; can lift pallets"),
}
#: the fake planner's price per helper: tau_help (tau_new = 1)
PRICES = {"forklift_1": 4, "forklift_2": 9}


class Bus:
    """Delivers the agents' Publish effects to each other, runs planner calls and reasoning
    inline (or holds planner calls), and keeps every event line for the assertions."""

    def __init__(self, robots=ROBOTS, faults: dict | None = None) -> None:
        self.now = 0.0
        self.agents = {
            # check_plans off: the stand-in planner's paths and prices are not real plans
            rid: RobotAgent(AgentConfig(robot_id=rid, session=SESSION, check_plans=False,
                                        **params), GRID,
                            make_reasoner("template"), now=0.0, nonce="n",
                            faults=(faults or {}).get(rid))
            for rid, params in robots.items()}
        self.dead: set[str] = set()
        self.drop = lambda kind, src, dst, fields: False
        self.hold_planner = False
        self.held: list[tuple[str, CallPlanner]] = []
        self.events: list[dict] = []
        self.published: list[tuple[str, Publish]] = []
        self.crashed: list[str] = []
        self.watching: dict[str, frozenset[str]] = {}
        self.silent: set[str] = set()         # alive, but their state never arrives
        for rid, agent in self.agents.items():
            self.run(rid, agent.start(self.now))
        self.peers()

    # ----------------------------------------------------------------- plumbing
    def run(self, rid: str, effects: list) -> None:
        queue = [(rid, e) for e in effects]
        while queue:
            src, effect = queue.pop(0)
            if src in self.dead:
                continue
            for dst, more in self._do(src, effect):
                queue += [(dst, e) for e in more]

    def _do(self, src: str, effect):
        agent = self.agents[src]
        if isinstance(effect, Log):
            self.events.append({"robot": src, "event": effect.kind, **effect.data})
        elif isinstance(effect, Crash):
            self.crashed.append(src)
        elif isinstance(effect, Watch):
            self.watching[src] = effect.robots
        elif isinstance(effect, Think):
            yield src, agent.on_thought(effect.token, effect.work(), "", self.now)
        elif isinstance(effect, CallPlanner):
            if self.hold_planner:
                self.held.append((src, effect))
            else:
                yield src, agent.on_planner(effect.token, self.plan(src, effect), "", self.now)
        elif isinstance(effect, Publish):
            self.published.append((src, effect))
            yield from self._deliver(src, effect)

    def _deliver(self, src: str, p: Publish):
        f = p.fields
        targets = [r for r in self.agents if r != src] if p.kind == "request" else [p.target]
        for dst in targets:
            if dst in self.dead or dst not in self.agents or self.drop(p.kind, src, dst, f):
                continue
            a = self.agents[dst]
            if p.kind == "request":
                yield dst, a.on_request(RequestIn(
                    f["request_id"], f["requester_id"], f["attempt"], f["description"],
                    f["conflict_id"], f["conflict_description"], tuple(f["conflict_cell"]),
                    f["conflict_duration"], tuple(f["required_capabilities"]),
                    f["requester_capabilities"]), self.now)
            elif p.kind == "offer":
                yield dst, a.on_offer(Offer(
                    f["helper_id"], f["can_help"], f["tau_help"], f["tau_new"],
                    tuple(f["helper_cell"]), f["distance_to_conflict"], f["request_id"],
                    decline_reason=f["decline_reason"], attempt=f["attempt"],
                    solve_seconds=f["solve_seconds"]), self.now)
            elif p.kind == "confirmation":
                yield dst, a.on_confirmation(ConfirmationIn(
                    f["request_id"], f["requester_id"], f["helper_id"], f["decision"],
                    f["sequence"]), self.now)
            elif p.kind == "ack":
                yield dst, a.on_ack(AckIn(f["request_id"], f["helper_id"], f["requester_id"],
                                          f["result"], f["sequence"], f["reason"]), self.now)

    def plan(self, rid: str, call: CallPlanner) -> PlanOutcome:
        """Fake planner: own tasks -> a two-cell path; help -> start, x_c, drop site."""
        start = tuple(call.start)
        if not call.help_spec:
            return PlanOutcome("optimal", "", [start, start], 1)
        drop = tuple(call.regions[planning.DROP_REGION][0])
        tau = PRICES.get(rid, 5)
        return PlanOutcome("optimal", "", [start, X_C, drop], 2, 1, tau, 1, 0.01)

    def release_planner(self) -> None:
        held, self.held = self.held, []
        self.hold_planner = False
        for src, call in held:
            self.run(src, self.agents[src].on_planner(call.token, self.plan(src, call), "",
                                                      self.now))

    def advance(self, seconds: float, step: float = 0.25) -> None:
        end = self.now + seconds
        while self.now < end - 1e-9:
            self.now = min(end, self.now + step)
            for rid, agent in self.agents.items():
                if rid in self.dead:
                    continue
                for robot in sorted(self.watching.get(rid, ())):     # their state heartbeat
                    peer = self.agents[robot]
                    if robot not in self.dead and robot not in self.silent:
                        self.run(rid, agent.on_peer_state(robot, peer.plan_revision,
                                                          peer.plan_step, self.now))
                self.run(rid, agent.tick(self.now))

    def peers(self) -> None:
        live = [r for r in self.agents if r not in self.dead]
        for rid in live:
            self.run(rid, self.agents[rid].on_peers(live, self.now))

    def kill(self, rid: str) -> None:
        self.dead.add(rid)
        self.peers()

    def world(self, steps: dict[str, int] | None = None, carrying: tuple[str, ...] = (),
              pallets: tuple = (X_C,)) -> None:
        """Publish a world state: every robot at its plan step (``steps``), else where it is;
        the pallet at x_c unless ``pallets`` says otherwise."""
        robots = []
        for rid, a in self.agents.items():
            if rid in self.dead:
                continue
            step = min((steps or {}).get(rid, a.plan_step), len(a.plan) - 1)
            robots.append(PeerState(rid, a.plan[step], tuple(a.plan), step, a.plan_revision,
                                    rid in carrying))
        for rid in [r for r in self.agents if r not in self.dead]:
            self.run(rid, self.agents[rid].on_world(robots, list(pallets), self.now))

    def conflict(self, rid: str = "mobile_1", cid: str = "c1", cell=X_C) -> str:
        self.run(rid, self.agents[rid].on_conflict(
            ConflictIn(cid, rid, "A pallet blocks the aisle", "pallet", cell), self.now))
        return self.request_id(rid)

    # ----------------------------------------------------------------- queries
    def request_id(self, rid: str) -> str:
        return next(p.fields["request_id"] for s, p in self.published
                    if s == rid and p.kind == "request")

    def of(self, kind: str, robot: str | None = None, **match) -> list[dict]:
        return [e for e in self.events if e["event"] == kind
                and (robot is None or e["robot"] == robot)
                and all(e.get(k) == v for k, v in match.items())]

    def acks(self, result: AckResult, helper: str | None = None) -> list[dict]:
        return [p.fields for s, p in self.published if p.kind == "ack"
                and p.fields["result"] == int(result) and (helper is None or s == helper)]

    def confs(self, decision: Decision, helper: str | None = None) -> list[dict]:
        return [p.fields for _, p in self.published if p.kind == "confirmation"
                and p.fields["decision"] == int(decision)
                and (helper is None or p.fields["helper_id"] == helper)]

    def session(self, rid: str = "mobile_1"):
        return next(iter(self.agents[rid].requests.values())).session


@pytest.fixture
def bus() -> Bus:
    return Bus()


def test_happy_path_completed_closed_and_the_requester_replans(bus):
    rid = bus.conflict()
    picker, f1 = bus.agents["mobile_1"], bus.agents["forklift_1"]
    assert picker.status == "blocked" and picker.current_request == rid
    assert bus.acks(AckResult.COMMITTED, "forklift_1")          # the cheaper helper
    assert f1.status == "helping" and f1.helper.committed == rid
    assert bus.confs(Decision.REJECT, "forklift_2")
    # the helper moves: progress, then the pallet is set down -> COMPLETED -> CLOSE
    bus.world({"forklift_1": 1})
    bus.world({"forklift_1": 2})
    assert bus.of("help_completed", "forklift_1")
    assert bus.session().phase is Phase.COMPLETED
    assert bus.confs(Decision.CLOSE, "forklift_1")
    assert f1.helper.unclosed == [] and not f1.helper.busy
    # the requester re-planned its own tasks from where it stands
    assert bus.of("plan_adopted", "mobile_1", why="help completed: own tasks")
    assert picker.status == "executing"
    sent = len(bus.acks(AckResult.COMPLETED))
    bus.advance(30.0)
    assert len(bus.acks(AckResult.COMPLETED)) == sent            # no re-send after CLOSE


def test_completed_is_resent_until_closed_and_a_late_accept_is_not_readopted(bus):
    bus.drop = lambda kind, src, dst, f: kind == "confirmation" and \
        f["decision"] == Decision.CLOSE and len(bus.confs(Decision.CLOSE)) <= 1
    bus.conflict()
    f1 = bus.agents["forklift_1"]
    bus.world({"forklift_1": 2})
    assert f1.helper.unclosed                                    # the first CLOSE was lost
    bus.advance(1.0)
    assert len(bus.acks(AckResult.COMPLETED, "forklift_1")) >= 2
    assert f1.helper.unclosed == []
    # a late re-sent ACCEPT of the finished job: re-acked COMPLETED, nothing adopted
    revision = f1.plan_revision
    rid = bus.request_id("mobile_1")
    bus.run("forklift_1", f1.on_confirmation(ConfirmationIn(
        rid, "mobile_1", "forklift_1", int(Decision.ACCEPT), 10), bus.now))
    assert f1.plan_revision == revision and not f1.helper.busy
    assert bus.acks(AckResult.COMPLETED, "forklift_1")[-1]["sequence"] == 10


def test_helper_killed_after_commit_is_reauctioned_to_the_other(bus):
    rid = bus.conflict()
    bus.kill("forklift_1")
    session = bus.session()
    assert bus.of("reauction", "mobile_1")[0]["excluded"] == ["forklift_1"]
    assert session.attempt == 1
    committed = bus.acks(AckResult.COMMITTED, "forklift_2")
    assert committed and committed[0]["request_id"] == rid
    assert session.phase is Phase.COMMITTED and session.winner == "forklift_2"
    # the re-broadcast carried attempt 1 and the offers answered it
    assert [p.fields["attempt"] for s, p in bus.published if p.kind == "request"] == [0, 1]
    offers = [p.fields["attempt"] for s, p in bus.published
              if p.kind == "offer" and s == "forklift_2" and p.fields["can_help"]]
    assert offers == [0, 1]


def test_commitment_deadline_without_progress_reauctions(bus):
    bus.conflict()
    bus.world()                                                  # first sight: no progress yet
    session = bus.session()
    deadline = session.next_deadline()
    assert deadline == pytest.approx(bus.now + SESSION.commitment_seconds(4))
    bus.advance(4.0)
    bus.world({"forklift_1": 1})                                 # progress pushes it on
    assert session.next_deadline() > deadline
    bus.advance(SESSION.commitment_seconds(4) + 0.5)
    assert bus.of("commitment_timeout", "mobile_1")
    assert bus.confs(Decision.CANCEL, "forklift_1")
    assert session.winner == "forklift_2"                        # forklift_1 excluded
    assert not bus.agents["forklift_1"].helper.busy              # the CANCEL freed it


def test_helper_reset_sends_failed_until_closed_and_the_request_is_reauctioned(bus):
    bus.drop = lambda kind, src, dst, f: kind == "ack" and f["result"] == AckResult.FAILED \
        and len(bus.acks(AckResult.FAILED)) <= 1
    bus.conflict()
    f1 = bus.agents["forklift_1"]
    bus.run("forklift_1", f1.reset("test", bus.now, "m"))
    assert f1.helper.unclosed and bus.session().phase is Phase.COMMITTED   # FAILED was lost
    bus.advance(1.0)
    assert f1.helper.unclosed == []
    assert bus.of("helper_failed", "mobile_1") and bus.session().winner == "forklift_2"


def test_helper_shutdown_tells_the_requester(bus):
    bus.conflict()
    bus.run("forklift_1", bus.agents["forklift_1"].shutdown(bus.now))
    assert bus.acks(AckResult.FAILED, "forklift_1")
    assert bus.agents["forklift_1"].status == "offline"
    assert bus.agents["forklift_1"].plan == [bus.agents["forklift_1"].cell]     # halted
    assert bus.session().winner == "forklift_2"


def test_helper_whose_requester_is_gone_releases_the_commitment(bus):
    bus.conflict()
    f1 = bus.agents["forklift_1"]
    assert f1.helper.busy
    bus.kill("mobile_1")
    assert not f1.helper.busy and f1.status != "helping"
    assert bus.of("requester_lost", "forklift_1")
    assert bus.of("plan_adopted", "forklift_1", why="halt: requester mobile_1 gone")
    assert bus.of("ready", "forklift_1", why="requester gone")          # own tasks re-planned


def test_accept_rechecks_availability_after_the_offer():
    bus = Bus(faults={"forklift_1": Faults(hold_offers=True)})
    f1 = bus.agents["forklift_1"]
    bus.conflict()
    # forklift_1 picks up a load while its offer is held, then the offer goes out
    bus.world(carrying=("forklift_1",))
    assert f1.unavailable() == "carrying a load"
    bus.run("forklift_1", f1.set_faults(hold_offers=False))
    bus.advance(6.0)                                             # window closes: f1 is best
    refused = bus.acks(AckResult.REFUSED, "forklift_1")
    assert refused and "carrying" in refused[0]["reason"]
    assert bus.session().winner == "forklift_2"


def test_first_strategy_follows_gated_arrival():
    bus = Bus(faults={"forklift_1": Faults(hold_offers=True)})
    bus.agents["mobile_1"].cfg.session = SessionConfig(**{**vars(SESSION), "strategy": "first"})
    bus.conflict()
    bus.run("forklift_1", bus.agents["forklift_1"].set_faults(hold_offers=False))
    assert bus.session().winner == "forklift_2"                  # it arrived first


def test_offer_delay_and_crash_faults():
    bus = Bus(faults={"forklift_1": Faults(offer_delay=2.0, crash_after_offer=True)})
    bus.conflict()
    assert not bus.of("offer", "forklift_1")
    bus.advance(2.5)
    assert bus.of("offer", "forklift_1") and bus.crashed == ["forklift_1"]
    assert bus.agents["forklift_1"].crashing


def test_dropped_confirmation_is_resent(bus):
    bus2 = Bus(faults={"forklift_1": Faults(drop_confirmations=1)})
    bus2.conflict()
    assert bus2.of("test_dropped_confirmation", "forklift_1")
    assert not bus2.acks(AckResult.COMMITTED)
    bus2.advance(1.0)
    assert bus2.acks(AckResult.COMMITTED, "forklift_1")[0]["sequence"] == 1


def test_window_closes_early_once_update_expected_drops_a_silent_robot():
    bus = Bus()
    bus.hold_planner = True
    bus.conflict()
    session = bus.session()
    assert session.phase is Phase.COLLECTING
    bus.kill("forklift_2")                  # silent, then gone: the window must not wait
    bus.release_planner()
    assert session.phase is not Phase.COLLECTING and session.winner == "forklift_1"


def test_maps_stay_bounded(bus):
    picker = bus.agents["mobile_1"]
    lone = Bus({"mobile_1": ROBOTS["mobile_1"]})
    agent = lone.agents["mobile_1"]
    for i in range(3 * MAX_OPEN_REQUESTS):
        lone.conflict(cid=f"c{i}")
    assert sum(1 for r in agent.requests.values() if r.session.active) == MAX_OPEN_REQUESTS
    assert lone.of("ignored", "mobile_1", what="too many open requests")
    bus.run("mobile_1", picker.reset("bounded", bus.now, "x"))
    assert len(picker.requests) == 0
    for i in range(MAX_CONFLICTS + 50):
        bus.run("mobile_1", picker.on_conflict(ConflictIn(f"x{i}", "mobile_1", "wall", "wall",
                                                          (2, 2)), bus.now))   # a rack cell
    assert len(picker._conflicts_seen) <= MAX_CONFLICTS           # noqa: SLF001
    for i in range(MAX_FINISHED_SESSIONS + 20):
        lone.conflict(cid=f"f{i}")
        lone.advance(6.0, step=3.0)          # nobody answers: the session fails
        lone.run("mobile_1", agent.on_peers([], lone.now))
    assert len(agent.requests) <= MAX_FINISHED_SESSIONS + MAX_OPEN_REQUESTS


def test_stale_tokens_after_reset_are_ignored():
    bus = Bus()
    bus.hold_planner = True
    bus.conflict()
    f1 = bus.agents["forklift_1"]
    bus.run("forklift_1", f1.reset("test", bus.now, "m"))
    bus.release_planner()                   # answers to calls made before the reset
    assert not bus.of("offer", "forklift_1")


def test_malformed_test_faults_are_ignored():
    bus = Bus()
    agent = bus.agents["forklift_1"]
    bus.run("forklift_1", agent.set_faults(hold_offers="false", drop_confirmations=-1,
                                           nonsense=3, offer_delay=1))
    assert agent.faults == Faults(offer_delay=1.0)
    assert len(bus.of("ignored", "forklift_1", what="test fault")) == 3


def test_parameter_checks_without_dds():
    from help_agent import robot_config
    from help_agent.parameters import PARAMETERS

    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(tasks=["F(dock_west)"], start_cell=[0, 9])
    assert robot_config.check_values(values) == ""
    for change, words in (({"start_cell": [2, 2]}, "not a free cell"),
                          ({"start_cell": [1, 2, 3]}, "start_cell must be"),
                          ({"tasks": ["F(nowhere)"]}, "unknown region"),
                          ({"strategy": "cheapest"}, "strategy"),
                          ({"commit_margin": 0.0}, "commit_margin must be > 0"),
                          ({"max_reauctions": -1}, "max_reauctions")):
        assert words in robot_config.check_values({**values, **change}), change
    assert robot_config.faults_from(values) == Faults()
    config = robot_config.agent_config("forklift_1", values, planner_wait=5.0)
    assert config.session.commit_margin == values["commit_margin"]
    assert config.start_cell == (0, 9) and config.tasks == ("F(dock_west)",)


def test_planner_failure_is_a_decline_with_the_plan_status():
    from help_common.constants import PlanStatus

    bus = Bus()
    original = bus.plan

    def plan(rid, call):
        if call.help_spec and rid == "forklift_2":
            return PlanOutcome("infeasible", "no path in time", [])
        return original(rid, call)

    bus.plan = plan
    rid = bus.conflict()
    declines = [p.fields for s, p in bus.published if p.kind == "offer" and s == "forklift_2"]
    assert declines and not declines[0]["can_help"] and declines[0]["request_id"] == rid
    assert declines[0]["plan_status"] == int(PlanStatus.INFEASIBLE)
    assert "no path in time" in declines[0]["decline_reason"]


def test_a_committed_helper_whose_state_stops_counts_as_gone(bus):
    """The helper's RobotState is the heartbeat: silent for helper_silence s (the process hung
    or died without the graph noticing yet) means a re-auction."""
    bus.agents["mobile_1"].cfg.session = SessionConfig(**{**vars(SESSION),
                                                          "commit_margin": 60.0})
    bus.conflict()
    bus.advance(1.0)
    assert bus.watching["mobile_1"] == {"forklift_1"}
    bus.silent.add("forklift_1")
    bus.advance(AgentConfig("x").helper_silence + 1.0)
    assert bus.of("helper_silent", "mobile_1")
    assert bus.of("reauction", "mobile_1")[0]["excluded"] == ["forklift_1"]
    assert bus.session().winner == "forklift_2"
    bus.advance(1.0)
    assert bus.watching["mobile_1"] == {"forklift_2"}


def test_progress_in_the_helper_state_pushes_the_deadline(bus):
    bus.conflict()
    session = bus.session()
    f1 = bus.agents["forklift_1"]
    bus.advance(1.0)
    deadline = session.next_deadline()
    f1.plan_step = 1                                  # its own state reports the next step
    bus.advance(1.0)
    assert session.next_deadline() > deadline


def test_a_re_reported_conflict_is_asked_once_and_again_after_a_restart():
    """The detector re-reports a persisting conflict under its id: one request per robot
    memory; a restarted robot (fresh agent) asks again."""
    def requests(bus):
        return [p.fields["request_id"] for s, p in bus.published
                if p.kind == "request" and s == "mobile_1"]

    bus = Bus()
    bus.conflict()
    bus.conflict()                                  # re-report while the request lives
    assert len(set(requests(bus))) == 1
    fresh = Bus()                                   # the same robot after a restart
    fresh.conflict()
    assert len(set(requests(fresh))) == 1


def test_restarted_robot_replans_from_where_the_simulator_has_it():
    """A restarted robot plans from its launch cell; the simulator, which has it elsewhere and
    runs another revision, refuses that plan: the robot plans again from the world's cell,
    once per refused revision."""
    bus = Bus()
    picker = bus.agents["mobile_1"]
    assert picker.plan[0] == (7, 3)
    elsewhere = (7, 1)
    refused_revision = picker.plan_revision
    world = [PeerState("mobile_1", elsewhere, (elsewhere,), 0, refused_revision + 40, False)]
    effects = picker.on_world(world, [], bus.now)
    calls = [e for e in effects if isinstance(e, CallPlanner)]
    assert len(calls) == 1 and tuple(calls[0].start) == elsewhere
    assert [e.kind for e in effects if isinstance(e, Log)].count("plan_refused") == 1
    assert not [e for e in picker.on_world(world, [], bus.now) if isinstance(e, CallPlanner)]
    bus.run("mobile_1", picker.on_planner(calls[0].token, bus.plan("mobile_1", calls[0]), "",
                                          bus.now))
    assert picker.plan[0] == elsewhere and picker.plan_revision > refused_revision


def test_plan_the_simulator_runs_is_not_replanned():
    bus = Bus()
    picker = bus.agents["mobile_1"]
    here = picker.plan[0]
    world = [PeerState("mobile_1", here, tuple(picker.plan), 0, picker.plan_revision, False)]
    assert not [e for e in picker.on_world(world, [], bus.now) if isinstance(e, CallPlanner)]
    # an older revision in the world whose robot stands where our plan starts: in flight
    world = [PeerState("mobile_1", here, (here,), 0, picker.plan_revision - 1, False)]
    assert not [e for e in picker.on_world(world, [], bus.now) if isinstance(e, CallPlanner)]


def test_conflict_cell_clear_without_the_help_closes_the_request_after_the_grace(bus):
    """A dead helper's plan (or a person) moved the pallet: the requester must not wait for a
    COMPLETED that cannot come. It cancels the award and goes on."""
    rid = bus.conflict()
    picker = bus.agents["mobile_1"]
    assert bus.session().phase is Phase.COMMITTED
    bus.world(pallets=((2, 0),))                           # the pallet lies elsewhere
    bus.advance(CLEARED_GRACE - 1.0)
    bus.world(pallets=((2, 0),))
    assert bus.session().blocking and not bus.of("conflict_cleared")
    bus.advance(1.5)
    bus.world(pallets=((2, 0),))
    assert bus.of("conflict_cleared", "mobile_1", request_id=rid)
    assert bus.session().phase is Phase.CANCELLED
    assert bus.confs(Decision.CANCEL, "forklift_1")        # the helper is freed
    assert picker.status != "blocked" and picker.current_request == ""
    assert not bus.agents["forklift_1"].helper.busy


def test_pallet_carried_by_the_committed_helper_is_the_help_not_a_clear_cell(bus):
    bus.conflict()
    for _ in range(3):
        bus.world({"forklift_1": 1}, carrying=("forklift_1",), pallets=())
        bus.advance(CLEARED_GRACE)
    assert not bus.of("conflict_cleared")
    assert bus.session().phase is Phase.COMMITTED


def test_a_clear_cell_that_fills_again_restarts_the_grace(bus):
    bus.conflict()
    bus.world(pallets=())
    bus.advance(CLEARED_GRACE - 1.0)
    bus.world()                                            # the pallet is back at x_c
    bus.advance(2.0)
    bus.world(pallets=())
    assert not bus.of("conflict_cleared") and bus.session().blocking


def _world_with(bus, rid: str, cell, revision_offset: int = 40):
    """Every robot as its plan has it, except ``rid``: the simulator has it at ``cell`` on
    another plan revision (its last plan was refused)."""
    robots = []
    for other, a in bus.agents.items():
        if other == rid:
            robots.append(PeerState(rid, cell, (cell,), 0, a.plan_revision + revision_offset,
                                    False))
        else:
            robots.append(PeerState(other, a.plan[0], tuple(a.plan), 0, a.plan_revision, False))
    return robots


def test_a_refused_help_plan_is_planned_again_from_the_world_cell(bus):
    """The helper halted at a cell it had already left (the halt raced the simulator), so the
    simulator refuses its help plan: it plans the same help again from where it stands,
    keeps the commitment (no second COMMITTED), once per refused revision."""
    rid = bus.conflict()
    f1 = bus.agents["forklift_1"]
    assert f1.helper.committed == rid
    moved_to = (f1.plan[0][0], f1.plan[0][1] + 1)
    committed = len(bus.acks(AckResult.COMMITTED, "forklift_1"))
    world = _world_with(bus, "forklift_1", moved_to)
    effects = f1.on_world(world, [X_C], bus.now)
    calls = [e for e in effects if isinstance(e, CallPlanner)]
    assert len(calls) == 1 and tuple(calls[0].start) == moved_to and calls[0].help_spec
    assert not [e for e in f1.on_world(world, [X_C], bus.now) if isinstance(e, CallPlanner)]
    bus.run("forklift_1", f1.on_planner(calls[0].token, bus.plan("forklift_1", calls[0]), "",
                                        bus.now))
    assert f1.plan[0] == moved_to and f1.status == "helping" and f1.helper.committed == rid
    assert len(bus.acks(AckResult.COMMITTED, "forklift_1")) == committed
    # the new help plan completes the help as the first would have
    bus.world({"forklift_1": len(f1.plan) - 1})
    assert bus.of("help_completed", "forklift_1", request_id=rid)


def test_a_help_plan_that_cannot_be_made_again_fails_the_commitment(bus):
    rid = bus.conflict()
    f1 = bus.agents["forklift_1"]
    moved_to = (f1.plan[0][0], f1.plan[0][1] + 1)
    effects = f1.on_world(_world_with(bus, "forklift_1", moved_to), [X_C], bus.now)
    call = next(e for e in effects if isinstance(e, CallPlanner))
    bus.run("forklift_1", f1.on_planner(call.token, PlanOutcome("infeasible", "no path", [], 0),
                                        "", bus.now))
    assert bus.of("help_failed", "forklift_1", request_id=rid)
    assert bus.acks(AckResult.FAILED, "forklift_1")
    assert not f1.helper.busy
    # the requester re-auctions to the other forklift
    assert bus.session().winner == "forklift_2"
