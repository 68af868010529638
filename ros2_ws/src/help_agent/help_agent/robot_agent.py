"""The robot's behaviour as a plain core (no rclpy): events in, effects out.

``RobotAgent`` owns everything a robot decides: its cell, plan and status, its requester
sessions, its single help commitment, the request ids, a scheduler on the injected clock and
the bounds on every map it keeps. The node (``robot_node``) only turns ROS callbacks into the
events below (each after ``help_common.validation`` accepted the message) and carries out the
effects each returns::

    events                                   effects
    on_conflict / on_request / on_offer      Publish(kind, target, fields)  one protocol message
    on_confirmation / on_ack / on_world      CallPlanner(token, ...)        a PlanPath call
    on_planner / on_thought / tick           Think(token, work)             run reasoning
    on_peers / reset / shutdown              PublishState(fields)           the robot's state
                                             Log(kind, data)                an events line
                                             ForgetCalls / Crash            (reset, test faults)

Planner and reasoning results come back as ``on_planner(token, ...)`` / ``on_thought(token,
...)``; a token issued before a reset is stale and ignored. Time is ``now`` (seconds on the
node's steady clock), so the unit tests drive the agent with a fake clock and a fake planner.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from help_agent import plan_check, planning
from help_agent.protocol import (
    FinalConfig,
    HelperReply,
    HelperState,
    Phase,
    Rebroadcast,
    Reply,
    RequesterSession,
    SendConfirmation,
    SessionConfig,
    SessionEvent,
)
from help_agent.reasoning import (
    ConflictInfo,
    HelpAnswer,
    HelpSite,
    HelpStl,
    RequestInfo,
    RobotProfile,
)
from help_common.capabilities import ability_of
from help_common.constants import Decision, PlanStatus, RobotStatus
from help_common.rate_limit import KeyedLimiter
from help_common.types import Cell, Offer
from help_common.validation import DropLog

#: Finished requester sessions kept (to answer late acks and duplicates), oldest evicted.
MAX_FINISHED_SESSIONS = 32
#: Open requests at most (a flood of conflict reports cannot open sessions without bound).
MAX_OPEN_REQUESTS = 8
#: Conflict ids remembered (the detector re-reports a persisting conflict under its id).
MAX_CONFLICTS = 256
#: A known conflict re-reported after its help round ended is asked again no sooner than this
#: (and two bidding windows) after that round began; ``conflict_duplicate`` is logged at most
#: once per ``DUPLICATE_LOG_S`` per conflict while nothing is done about it.
DUPLICATE_RETRY_S = 10.0
DUPLICATE_LOG_S = 10.0
#: Answered requests the helper remembers.
ANSWER_MEMORY = 512
#: Scheduled actions at most (test offer delays, retries of own planning).
MAX_SCHEDULED = 256
#: Cells remembered per other robot, to check the helper_cell of its offers against.
SEEN_CELLS = 64
#: Requesters whose request rate is tracked (least recently seen forgotten first).
MAX_TRACKED_REQUESTERS = 256


@dataclass(frozen=True)
class IntakeConfig:
    """Bounds on the work other robots' help requests may cause here (issue #27: a signed
    flood from one compromised robot must not starve genuine rounds).

    Each requester has a token bucket (``rate`` requests/s sustained, ``burst`` at once); at
    most one request per requester is priced at a time (a newer one supersedes it); at most
    ``max_pricing`` requesters are priced at once, others are declined "busy"."""

    rate: float = 2.0
    burst: int = 16
    max_pricing: int = 4

    def __post_init__(self) -> None:
        if not self.rate > 0 or self.burst < 1 or self.max_pricing < 1:
            raise ValueError("intake needs rate > 0, burst >= 1 and max_pricing >= 1")



def plan_status(status: str) -> PlanStatus:
    """The wire constant of a planner status ('optimal' -> PlanStatus.OPTIMAL, else ERROR)."""
    try:
        return PlanStatus[str(status).upper()]
    except KeyError:
        return PlanStatus.ERROR


# --------------------------------------------------------------------------- plain messages


@dataclass(frozen=True)
class ConflictIn:
    """A conflict report from this robot's detector."""

    conflict_id: str
    robot_id: str
    description: str
    object_type: str
    cell: Cell
    duration: int = 0


@dataclass(frozen=True)
class RequestIn:
    """A help request of another robot."""

    request_id: str
    requester_id: str
    attempt: int
    description: str
    conflict_id: str
    conflict_description: str
    conflict_cell: Cell
    conflict_duration: int
    required_capabilities: tuple[str, ...]
    requester_capabilities: str


@dataclass(frozen=True)
class ConfirmationIn:
    request_id: str
    requester_id: str
    helper_id: str
    decision: int
    sequence: int


@dataclass(frozen=True)
class AckIn:
    request_id: str
    helper_id: str
    requester_id: str
    result: int
    sequence: int
    reason: str = ""


@dataclass(frozen=True)
class PeerState:
    """One robot as /world/state shows it."""

    robot_id: str
    cell: Cell
    plan: tuple[Cell, ...] = ()
    plan_step: int = 0
    plan_revision: int = 0
    carrying: bool = False
    capabilities: str = ""          # its own published capabilities ('' = unknown)


@dataclass(frozen=True)
class PlanOutcome:
    """A planner answer as plain data."""

    status: str
    message: str
    path: list[Cell]
    makespan: int = 0
    orig_makespan: int = 0
    tau_help: int = 0
    tau_new: int = 0
    solve_seconds: float = 0.0
    orig_path: list[Cell] = field(default_factory=list)   # X_orig (help plans only)


# --------------------------------------------------------------------------- effects


@dataclass(frozen=True)
class Publish:
    """Send one protocol message: kind request (broadcast), offer, confirmation or ack."""

    kind: str
    target: str
    fields: dict


@dataclass(frozen=True)
class CallPlanner:
    token: int
    start: Cell
    spec: str
    help_spec: str
    regions: dict
    what: str
    wait: float          # how long to wait for an undiscovered planner service (s)


@dataclass(frozen=True)
class Think:
    token: int
    work: Callable[[], Any]
    what: str


@dataclass(frozen=True)
class PublishState:
    fields: dict


@dataclass(frozen=True)
class Log:
    kind: str
    data: dict


@dataclass(frozen=True)
class ForgetCalls:
    """Drop every planner call and reasoning job in flight (their tokens are stale)."""


@dataclass(frozen=True)
class Crash:
    """TEST ONLY: the process must die after ``delay`` seconds."""

    delay: float


@dataclass(frozen=True)
class Watch:
    """Subscribe to exactly these robots' RobotState (the committed helpers): their state,
    re-published every state period, is the heartbeat and the progress report."""

    robots: frozenset[str]


Effect = Publish | CallPlanner | Think | PublishState | Log | ForgetCalls | Crash | Watch


@dataclass
class Faults:
    """Test-only fault injection (only when the process was started with the test flag)."""

    drop_confirmations: int = 0
    offer_delay: float = 0.0
    crash_after_offer: bool = False
    hold_offers: bool = False


@dataclass
class AgentConfig:
    """The robot's parameters as the agent needs them."""

    robot_id: str
    robot_type: str = "forklift"
    capabilities: str = ""
    start_cell: Cell = (0, 0)
    tasks: tuple[str, ...] = ()
    session: SessionConfig = field(default_factory=SessionConfig)
    planner_wait: float = 5.0     # how long an offer waits for an undiscovered planner (s)
    helper_silence: float = 8.0   # s without a state from a committed helper: it is gone
    #: check every planner answer and every peer's offer (plan_check); off only for tests
    #: whose stand-in planner answers no real plans
    check_plans: bool = True
    intake: IntakeConfig = field(default_factory=IntakeConfig)


@dataclass
class OfferedHelp:
    """What a helper remembers about an offer, to execute it on ACCEPT."""

    request_id: str
    requester_id: str
    cell: Cell
    site: HelpSite
    help_stl: str
    stl_source: str
    path: list[Cell]


#: Seconds the world must show a blocking request's conflict cell clear (no pallet there, the
#: committed helper not carrying it) before the requester closes the request itself.
CLEARED_GRACE = 5.0


@dataclass
class _Pricing:
    """The one request of a requester this robot is pricing (reasoning / planner calls in
    flight), and the newer one of the same requester that supersedes it, if any."""

    msg: RequestIn
    calls: int = 0                       # reasoning jobs and planner calls in flight
    next: RequestIn | None = None        # started once the work in flight has returned


@dataclass
class _Request:
    session: RequesterSession
    fields: dict
    clear_since: float | None = None     # when the world first showed x_c clear, else None


class RobotAgent:
    """One robot's decisions, as a state machine over events with a fake-able clock."""

    def __init__(self, config: AgentConfig, grid: Any, reasoner: Any, *, now: float = 0.0,
                 nonce: str = "0", faults: Faults | None = None) -> None:
        self.cfg = config
        self.robot_id = config.robot_id
        self.grid = grid
        self.reasoner = reasoner
        self.faults = faults or Faults()
        self.helper = HelperState(self.robot_id, memory=ANSWER_MEMORY,
                                  finals=_final_config(config.session))
        self.requests: OrderedDict[str, _Request] = OrderedDict()
        self._conflicts_seen: OrderedDict[str, str] = OrderedDict()
        self._conflict_times: dict[str, list[float]] = {}   # key -> [round began, logged]
        self._pending: dict[int, Callable[..., None]] = {}
        self._scheduled: list[tuple[float, int, Callable[[], None]]] = []
        self._held_offers: list[dict] = []
        self._tokens = itertools.count(1)
        self._request_counter = itertools.count()
        self._nonce = nonce
        self._out: list[Effect] = []
        self._now = now
        self._live: set[str] = set()
        self._world: dict[str, PeerState] = {}
        self._progress: dict[str, tuple[int, int]] = {}
        self._heard: dict[str, float] = {}        # committed helper -> last state seen
        self._watched: frozenset[str] = frozenset()
        self._pallets: list[Cell] = []
        self._help_done: tuple[str, int] | None = None
        self._plan_token = 0
        self._replanned_revision = -1   # own plan revision a refused-plan re-plan was made for
        self._limiter = self._make_limiter(config.intake)
        self._pricing: dict[str, _Pricing] = {}   # requester -> its request being priced
        self._job_of: dict[int, _Pricing] = {}    # token in flight -> the pricing it serves
        self._job: _Pricing | None = None         # the pricing whose continuation runs now
        self.intake_drops = DropLog()
        self.plan_checks_failed = 0     # planner answers that failed plan_check.check_plan
        self.offers_refused = 0         # peers' offers that failed plan_check.check_offer
        self.offer_drops = DropLog()    # when a refused offer is worth an event line
        self._seen: dict[str, deque[tuple[float, Cell]]] = {}  # robot -> (when, cell) seen
        self.crashing = False
        self.plan_revision = 0
        self._reset_state()

    # ================================================================= public events

    def start(self, now: float) -> list[Effect]:
        """First effects after construction: announce, publish the state, plan own tasks."""
        self._now = now
        self._log("started", robot_type=self.cfg.robot_type, cell=list(self.cell),
                  capabilities=self.cfg.capabilities, tasks=list(self.cfg.tasks),
                  backend=getattr(self.reasoner, "backend", ""),
                  strategy=self.cfg.session.strategy.value)
        self._state()
        self._plan_own("start")
        return self._drain()

    def reconfigure(self, config: AgentConfig, grid: Any, *, reset: bool, why: str,
                    now: float, nonce: str) -> list[Effect]:
        """New parameters; ``reset`` when they change who or where the robot is."""
        self.cfg = config
        self.grid = grid
        self.helper.final_config = _final_config(config.session)
        if (config.intake.rate, config.intake.burst) != (self._limiter.rate,
                                                         self._limiter.burst):
            self._limiter = self._make_limiter(config.intake)
        if reset:
            return self.reset(why, now, nonce)
        return self._drain()

    def reset(self, why: str, now: float, nonce: str) -> list[Effect]:
        """Forget every exchange and start over from the start cell (trial runner hook).

        Awards this robot holds as requester are cancelled; a help it holds is given up with
        FAILED (re-sent until the requester CLOSEs it)."""
        self._now = now
        self._withdraw(f"{self.robot_id} was reset")
        failed = self.helper.fail(f"{self.robot_id} was reset", now)
        self._send_ack(failed)
        self._out.append(ForgetCalls())
        self._pending.clear()
        self._pricing.clear()
        self._job_of.clear()
        self._scheduled.clear()
        self._held_offers.clear()
        self.requests.clear()
        self._conflicts_seen.clear()
        self._conflict_times.clear()
        self._heard.clear()
        self.helper.release_all()
        if failed.kind is Reply.ACK:
            self.helper.keep_final(failed, now)
        self._nonce = nonce
        self._reset_state()
        self._log("reset", reason=why, cell=list(self.cell), tasks=list(self.cfg.tasks),
                  capabilities=self.cfg.capabilities, peers=sorted(self._live))
        self._state()
        self._plan_own("reset")
        return self._drain()

    def shutdown(self, now: float) -> list[Effect]:
        """Withdraw awards, give up a held help (FAILED), tell the fleet this robot is gone."""
        self._now = now
        self._withdraw(f"{self.robot_id} shut down")
        self._send_ack(self.helper.fail(f"{self.robot_id} shut down", now))
        self._help_done = None
        self.current_request = ""
        # an offline robot must not go on moving in the simulator: its last plan is a halt
        self._adopt([self.cell], status=RobotStatus.OFFLINE, why="halt: shutdown")
        return self._drain()

    def set_faults(self, **values: Any) -> list[Effect]:
        """TEST ONLY (the node accepts this only under the test flag)."""
        applied = {}
        for key, value in values.items():
            current = getattr(self.faults, key, None)
            kind = type(current)
            ok = current is not None and (isinstance(value, kind) or (
                kind is float and isinstance(value, int) and not isinstance(value, bool)))
            if kind in (int, float) and ok and not 0 <= value <= 1000:
                ok = False
            if not ok:
                self._log("ignored", what="test fault", key=str(key)[:40],
                          value=str(value)[:40])
                continue
            setattr(self.faults, key, kind(value))
            applied[key] = kind(value)
        self._log("test_faults", **applied)
        if not self.faults.hold_offers and self._held_offers:
            held, self._held_offers = self._held_offers, []
            for fields in held:
                self._publish_offer(fields)
        return self._drain()

    def tick(self, now: float) -> list[Effect]:
        """Timers: scheduled actions, session deadlines and re-sends, final re-sends."""
        self._now = now
        if self._scheduled:
            due = sorted(s for s in self._scheduled if s[0] <= now)
            self._scheduled = [s for s in self._scheduled if s[0] > now]
            for _, _, action in due:
                action()
        for req in list(self.requests.values()):
            if req.session.active:
                self._apply(req, req.session.tick(now))
        self._check_heartbeats(now)
        resend, given_up = self.helper.tick(now)
        for reply in resend:
            self._send_ack(reply, resent=True)
        for reply in given_up:
            self._log("final_unacknowledged", request_id=reply.request_id,
                      result=reply.result.name if reply.result else "",
                      requester_id=reply.requester_id)
        return self._drain()

    def on_peers(self, live: Iterable[str], now: float) -> list[Effect]:
        """The robots whose help agents are in the graph now (refreshed periodically)."""
        self._now = now
        live = {r for r in live if r != self.robot_id}
        gone = self._live - live
        if live != self._live:
            self._log("peers", live=sorted(live), gone=sorted(gone),
                      new=sorted(live - self._live))
        self._live = live
        for robot in sorted(gone):
            self._log("robot_lost", robot_id=robot)
            released = self.helper.release_if_requester(robot)
            self.helper.forget_finals_of(robot)
            if released is not None:
                self._log("requester_lost", request_id=released, requester_id=robot)
                self._help_done = None
                self.current_request = ""
                self.status = RobotStatus.IDLE
                self._halt(f"requester {robot} gone")
                self._plan_own("requester gone")
        for req in list(self.requests.values()):
            for robot in sorted(gone):
                self._apply(req, req.session.helper_lost(robot, now))
            if req.session.active:
                self._apply(req, req.session.update_expected(live, now))
        return self._drain()

    @property
    def live(self) -> set[str]:
        return set(self._live)

    def on_peer_state(self, robot_id: str, plan_revision: int, plan_step: int,
                      now: float) -> list[Effect]:
        """A watched helper's own RobotState: it is alive, and maybe it progressed."""
        self._now = now
        if robot_id in self._watched:
            self._heard[robot_id] = now
            self._note_progress(robot_id, (int(plan_revision), int(plan_step)), now)
        return self._drain()

    def _note_progress(self, robot_id: str, mark: tuple[int, int], now: float) -> None:
        if self._progress.get(robot_id) not in (None, mark):
            for req in self.requests.values():
                self._apply(req, req.session.on_progress(robot_id, now))
        self._progress[robot_id] = mark

    def _committed_helpers(self) -> frozenset[str]:
        return frozenset(r.session.winner for r in self.requests.values()
                         if r.session.phase is Phase.COMMITTED and r.session.winner)

    def _check_heartbeats(self, now: float) -> None:
        """Committed helpers silent for ``helper_silence`` s count as gone; keep the watch set
        equal to the committed helpers."""
        for req in list(self.requests.values()):
            s = req.session
            if s.phase is not Phase.COMMITTED or not s.winner:
                continue
            heard = self._heard.setdefault(s.winner, now)
            if now - heard > self.cfg.helper_silence:
                self._log("helper_silent", request_id=s.request_id, helper_id=s.winner,
                          silent_for=round(now - heard, 2))
                self._heard.pop(s.winner, None)
                self._apply(req, s.helper_lost(s.winner, now))
        watched = self._committed_helpers()
        if watched != self._watched:
            for robot in self._watched - watched:
                self._heard.pop(robot, None)
            self._watched = watched
            self._out.append(Watch(watched))

    def on_world(self, robots: Sequence[PeerState], pallets: Sequence[Cell],
                 now: float) -> list[Effect]:
        """Ground truth from the simulator: own cell and progress, the others' plans."""
        self._now = now
        self._pallets = [tuple(c) for c in pallets]
        world = {}
        refused = False
        for r in robots:
            world[r.robot_id] = r
            if r.robot_id == self.robot_id:
                self.cell = tuple(r.cell)
                self.carrying = bool(r.carrying)
                if int(r.plan_revision) == self.plan_revision:
                    self.plan_step = int(r.plan_step)
                else:
                    # the simulator runs another plan and ours starts where we are not (we
                    # were restarted at our launch cell, or moved on while it was planned):
                    # it will refuse ours, so plan again from where we stand
                    refused = self.plan[0] != self.cell
            else:
                self._note_progress(r.robot_id, (int(r.plan_revision), int(r.plan_step)), now)
        for rid in [k for k in self._progress if k not in world and k not in self._watched]:
            del self._progress[rid]
        self._world = world
        self._note_seen(robots, now)
        self._check_help_done()
        self._check_conflicts_cleared(now)
        if refused and self._replanned_revision != self.plan_revision:
            if self.helper.committed is not None:
                # the help plan was made from a cell the robot had already left (its halt
                # raced the simulator): plan the same help again from where it stands
                self._replanned_revision = self.plan_revision
                self._log("plan_refused", revision=self.plan_revision,
                          plan_start=list(self.plan[0]), cell=list(self.cell),
                          request_id=self.helper.committed)
                self._replan_committed_help(self.helper.committed)
            elif not self.helper.busy and self._blocking_request() is None:
                self._replanned_revision = self.plan_revision
                self._log("plan_refused", revision=self.plan_revision,
                          plan_start=list(self.plan[0]), cell=list(self.cell))
                self._plan_own("plan refused by the simulator")
        return self._drain()

    def on_planner(self, token: int, outcome: PlanOutcome | None, error: str,
                   now: float) -> list[Effect]:
        """A planner answer (or a timeout / failure with ``outcome`` None)."""
        self._now = now
        then = self._pending.pop(token, None)
        job = self._job_of.pop(token, None)
        if job is not None:
            self._continue_pricing(job, lambda: then(outcome, error) if then else None)
        elif then is not None:
            then(outcome, error)
        return self._drain()

    def on_thought(self, token: int, result: Any, error: str, now: float) -> list[Effect]:
        """A reasoning result (``error`` set when the reasoning raised)."""
        self._now = now
        then = self._pending.pop(token, None)
        job = self._job_of.pop(token, None)
        if then is None:
            if job is not None:
                self._continue_pricing(job, lambda: None)
            return self._drain()
        if error:
            self._log("reasoning_failed", error=error)
            if job is not None:
                self._continue_pricing(job, lambda: self._decline(
                    job.msg, f"reasoning failed: {error}"[:200]))
        elif job is not None:
            self._continue_pricing(job, lambda: then(result))
        else:
            then(result)
        return self._drain()

    # ================================================================= requester side

    def on_conflict(self, c: ConflictIn, now: float) -> list[Effect]:
        self._now = now
        if self.crashing:
            return []
        if c.robot_id and c.robot_id != self.robot_id:
            self._log("ignored", what="conflict of another robot", robot_id=c.robot_id)
            return self._drain()
        key = c.conflict_id or f"cell-{c.cell[0]}-{c.cell[1]}"
        if key in self._conflicts_seen:
            # the detector re-reports while it persists; a robot that restarted has forgotten
            # the id and asks. A known one is not dropped silently: it is logged and, once its
            # round is over with the robot still blocked, asked again (no person needed).
            self._conflicts_seen.move_to_end(key)
            if not self._ask_again(key, now):
                return self._drain()
        if sum(1 for r in self.requests.values() if r.session.active) >= MAX_OPEN_REQUESTS:
            self._log("ignored", what="too many open requests", conflict_id=key)
            return self._drain()
        self._remember_conflict(key, "")
        self._conflict_times[key] = [now, -math.inf]
        conflict = ConflictInfo(key, c.description, c.object_type, tuple(c.cell),
                                int(c.duration))
        if not self.grid.is_free(conflict.cell):
            self._log("ignored", what="conflict outside the free map", conflict_id=key,
                      cell=list(conflict.cell))
            return self._drain()
        self._log("conflict", conflict_id=key, cell=list(conflict.cell),
                  description=c.description, object_type=c.object_type)
        profile = self._profile()
        self._think(lambda: self.reasoner.need_help(conflict, profile),
                    lambda need: self._after_need(conflict, need), "need_help")
        return self._drain()

    def _after_need(self, conflict: ConflictInfo, need: Any) -> None:
        self._log("need_help", conflict_id=conflict.conflict_id, needed=need.needed,
                  required=list(need.required), reason=need.reason, source=need.source)
        if not need.needed:
            return
        request_id = f"{self.robot_id}-{self._nonce}-{next(self._request_counter)}"
        self._remember_conflict(conflict.conflict_id, request_id)
        session = RequesterSession(request_id, self.robot_id, conflict.cell, now=self._now,
                                   config=self.cfg.session, expected_helpers=self._live,
                                   distance=self.grid.distance)
        fields = {"request_id": request_id, "requester_id": self.robot_id, "attempt": 0,
                  "description": need.description, "conflict_id": conflict.conflict_id,
                  "conflict_description": conflict.description,
                  "conflict_cell": conflict.cell, "conflict_duration": int(conflict.duration),
                  "required_capabilities": list(need.required),
                  "requester_capabilities": self.cfg.capabilities,
                  "bidding_window": float(self.cfg.session.bidding_window)}
        self.requests[request_id] = _Request(session, fields)
        self._evict_sessions()
        self.status = RobotStatus.BLOCKED
        self.current_request = request_id
        self._state()
        self._out.append(Publish("request", "", dict(fields)))
        self._log("request", request_id=request_id, conflict_id=conflict.conflict_id,
                  cell=list(conflict.cell), expected=sorted(session.expected),
                  strategy=session.config.strategy.value, description=need.description)

    def on_offer(self, offer: Offer, now: float) -> list[Effect]:
        self._now = now
        req = self.requests.get(offer.request_id)
        if req is None:
            self._log("ignored", what="offer for an unknown request",
                      request_id=offer.request_id, helper_id=offer.helper_id)
            return self._drain()
        offer = self._checked_offer(req, offer)
        self._apply(req, req.session.on_offer(offer, now))
        return self._drain()

    def _checked_offer(self, req: _Request, offer: Offer) -> Offer:
        """``offer``, or a decline in its place when it contradicts what this robot knows of
        its sender (``plan_check.check_offer``): never awarded, and the round need not wait
        for it. A genuine robot that lies (tau 0/0, cannot lift) is caught here."""
        session = req.session
        if (not self.cfg.check_plans or not offer.can_help
                or offer.request_id != session.request_id or offer.attempt != session.attempt):
            return offer                  # nothing to check, or the session ignores it
        peer = self._world.get(offer.helper_id)
        required = [a for a in (ability_of(p) for p in req.fields["required_capabilities"])
                    if a]
        problem = plan_check.check_offer(
            offer, self.grid, session.conflict_cell,
            seen_cells=self._seen_since(offer.helper_id, session.opened_at),
            capabilities=peer.capabilities if peer is not None else "", required=required)
        if not problem:
            return offer
        self.offers_refused += 1
        reason = (plan_check.OFFER_CHECK_PREFIX + problem)[:300]
        report = self.offer_drops.drop("help/offers", offer.helper_id, self._now,
                                       kind="offer check")
        if report is not None:
            self._log("offer_refused", request_id=offer.request_id, helper_id=offer.helper_id,
                      attempt=offer.attempt, tau_help=offer.tau_help, tau_new=offer.tau_new,
                      reason=reason, count=report, total=self.offers_refused)
        return dataclasses.replace(offer, can_help=False, decline_reason=reason)

    def _note_seen(self, robots: Sequence[PeerState], now: float) -> None:
        """Remember where the world showed each other robot lately (cell changes only,
        ``SEEN_CELLS`` per robot, robots gone from the world forgotten)."""
        present = set()
        for r in robots:
            if r.robot_id == self.robot_id:
                continue
            present.add(r.robot_id)
            trail = self._seen.setdefault(r.robot_id, deque(maxlen=SEEN_CELLS))
            cell = (int(r.cell[0]), int(r.cell[1]))
            if not trail or trail[-1][1] != cell:
                trail.append((now, cell))
        for rid in [k for k in self._seen if k not in present]:
            del self._seen[rid]

    def _seen_since(self, robot_id: str, since: float) -> list[Cell]:
        """Cells the world showed ``robot_id`` at from ``since`` on (with the cell it stood
        on then); empty when the world never showed it."""
        trail = list(self._seen.get(robot_id, ()))
        first = next((i for i, (t, _) in enumerate(trail) if t >= since), len(trail))
        return [cell for _, cell in trail[max(first - 1, 0):]]

    def on_ack(self, ack: AckIn, now: float) -> list[Effect]:
        self._now = now
        req = self.requests.get(ack.request_id)
        if req is None:
            self._log("ignored", what="ack for an unknown request",
                      request_id=ack.request_id, helper_id=ack.helper_id)
            return self._drain()
        if ack.requester_id and ack.requester_id != self.robot_id:
            self._log("ignored", what="ack addressed to another requester",
                      request_id=ack.request_id, helper_id=ack.helper_id)
            return self._drain()
        self._apply(req, req.session.on_ack(ack.helper_id, ack.result, ack.sequence,
                                            ack.reason, now, request_id=ack.request_id))
        return self._drain()

    def _apply(self, req: _Request, actions: list) -> None:
        """Carry out what a requester session decided."""
        session = req.session
        for action in actions:
            if isinstance(action, SendConfirmation):
                self._out.append(Publish("confirmation", action.helper_id, {
                    "request_id": session.request_id, "requester_id": self.robot_id,
                    "helper_id": action.helper_id, "decision": int(action.decision),
                    "strategy": action.strategy, "sequence": int(action.sequence),
                    "reason": action.reason}))
                self._log("confirmation", request_id=session.request_id,
                          helper_id=action.helper_id, decision=action.decision.name,
                          sequence=action.sequence, reason=action.reason)
            elif isinstance(action, Rebroadcast):
                req.fields["attempt"] = int(action.attempt)
                session.expected = set(self._live)
                self._out.append(Publish("request", "", dict(req.fields)))
            elif isinstance(action, SessionEvent):
                self._log(action.kind, request_id=session.request_id, text=action.text,
                          **action.data)
                if action.kind == "completed" and self.current_request == session.request_id:
                    self._back_to_own_tasks("help completed", only_if_still=True)

    def _check_conflicts_cleared(self, now: float) -> None:
        """Close a blocking request whose conflict cell the world shows clear for a while.

        After a fault the pallet may leave x_c without the help this request awarded (a dead
        helper's plan moved it, a person did): waiting for a COMPLETED that cannot come would
        block the requester for good. A committed helper carrying the pallet is the help
        itself, and it reports COMPLETED at its drop site; the grace covers that report.
        """
        for req in list(self.requests.values()):
            session = req.session
            if not session.blocking:
                continue
            cell = session.conflict_cell
            winner = self._world.get(session.winner) if session.winner else None
            clear = cell not in self._pallets and not (winner is not None and winner.carrying)
            if not clear:
                req.clear_since = None
                continue
            if req.clear_since is None:
                req.clear_since = now
            if now - req.clear_since < CLEARED_GRACE:
                continue
            self._log("conflict_cleared", request_id=session.request_id, cell=list(cell),
                      winner=session.winner or "")
            self._apply(req, session.cancel(f"the conflict cell {cell} is clear"))
            self._back_to_own_tasks("conflict cleared")

    def _blocking_request(self) -> RequesterSession | None:
        return next((r.session for r in self.requests.values() if r.session.blocking), None)

    def _withdraw(self, reason: str) -> None:
        for req in list(self.requests.values()):
            if req.session.active:
                self._apply(req, req.session.cancel(reason))

    def _evict_sessions(self) -> None:
        finished = [rid for rid, r in self.requests.items() if not r.session.active]
        while len(finished) > MAX_FINISHED_SESSIONS:
            del self.requests[finished.pop(0)]

    def _ask_again(self, key: str, now: float) -> bool:
        """A re-sent known conflict: True to start a new help round for it, else log
        ``conflict_duplicate`` (rate-limited) with why nothing is done now.

        A new round needs: no request of this robot open or being priced, this robot not
        committed to help another, and the last round for it begun at least
        ``DUPLICATE_RETRY_S`` (and two bidding windows) ago, which also covers an assessment
        (need_help) still in flight. The detector only re-reports a conflict that still blocks.
        """
        times = self._conflict_times.setdefault(key, [-math.inf, -math.inf])
        retry = max(DUPLICATE_RETRY_S, 2.0 * float(self.cfg.session.bidding_window))
        request_id = self._conflicts_seen.get(key, "")
        if any(r.session.active for r in self.requests.values()):
            why = "a request is open"
        elif self.helper.busy:
            why = "committed to help another robot"
        elif now - times[0] < retry:
            why = f"its last round began less than {retry:.0f} s ago"
        else:
            self._log("conflict_duplicate", conflict_id=key, request_id=request_id,
                      action="new_round")
            return True
        if now - times[1] >= DUPLICATE_LOG_S:
            times[1] = now
            self._log("conflict_duplicate", conflict_id=key, request_id=request_id,
                      action="none", why=why)
        return False

    def _remember_conflict(self, key: str, request_id: str) -> None:
        self._conflicts_seen[key] = request_id
        self._conflicts_seen.move_to_end(key)
        while len(self._conflicts_seen) > MAX_CONFLICTS:
            self._conflict_times.pop(self._conflicts_seen.popitem(last=False)[0], None)

    # ================================================================= helper side

    def unavailable(self) -> str:
        """Why this robot cannot take any help task now ('' when it can)."""
        blocking = self._blocking_request()
        if blocking is not None:
            return f"blocked myself, waiting for help ({blocking.request_id})"
        holder = self.helper.holder()
        if holder is not None:
            return f"busy: committed to {holder}"
        if self.carrying:
            return "carrying a load"
        return ""

    def on_request(self, msg: RequestIn, now: float) -> list[Effect]:
        """Admit a help request (rate limit, one pricing per requester, a bound on pricings
        in all), then price it: reasoning, then the planner, then an offer or a decline."""
        self._now = now
        if msg.requester_id == self.robot_id or self.crashing:
            return self._drain()
        if not self.helper.is_new_request(msg.request_id, msg.attempt, msg.requester_id):
            self._log("ignored", what="duplicate request", request_id=msg.request_id,
                      attempt=msg.attempt, requester_id=msg.requester_id)
            return self._drain()
        if not self._limiter.allow(msg.requester_id, now):
            self._intake_drop(msg, "rate limit")            # not answered, not remembered
            return self._drain()
        job = self._pricing.get(msg.requester_id)
        if job is not None:
            # the newer request supersedes: the work in flight is discarded when it returns
            older = job.next or job.msg
            self._intake_drop(older, "superseded")
            self._decline(older, f"superseded by {msg.request_id} (attempt {msg.attempt})")
            self.helper.reserve(msg.request_id, msg.requester_id, msg.attempt)
            job.next = msg
            return self._drain()
        if len(self._pricing) >= self.cfg.intake.max_pricing:
            self.helper.reserve(msg.request_id, msg.requester_id, msg.attempt)
            self._intake_drop(msg, "busy")
            self._decline(msg, f"busy: pricing {len(self._pricing)} other requests")
            return self._drain()
        self._price(msg)
        return self._drain()

    def _intake_drop(self, msg: RequestIn, reason: str) -> None:
        """Count a request not priced; an event once per requester and reason a minute."""
        report = self.intake_drops.drop("help/requests", msg.requester_id, self._now,
                                        kind=reason)
        if report is not None:
            self._log("request_dropped", reason=reason, requester_id=msg.requester_id,
                      request_id=msg.request_id, attempt=msg.attempt, count=report,
                      total=self.intake_drops.total)

    def _continue_pricing(self, job: _Pricing, step: Callable[[], None]) -> None:
        """A call of ``job`` returned: run ``step`` (its continuation) unless the pricing was
        superseded or forgotten; once nothing of it is in flight, start its successor."""
        job.calls -= 1
        current = self._pricing.get(job.msg.requester_id) is job
        if current and job.next is None:
            self._job = job
            try:
                step()
            finally:
                self._job = None
        if job.calls > 0 or not current:
            return
        del self._pricing[job.msg.requester_id]
        if job.next is not None:
            self._price(job.next)

    def _price(self, msg: RequestIn) -> None:
        """Start pricing ``msg`` (declined at once when this robot cannot help now)."""
        self.helper.reserve(msg.request_id, msg.requester_id, msg.attempt)
        self._log("request_received", request_id=msg.request_id, attempt=msg.attempt,
                  requester_id=msg.requester_id, cell=list(msg.conflict_cell))
        unavailable = self.unavailable()
        if unavailable:
            self._decline(msg, unavailable)
            return
        requester = self._world.get(msg.requester_id)
        try:
            site = planning.help_site(
                self.grid, msg.conflict_cell, known_paths=self._known_paths(),
                occupied=self._occupied(),
                requester_cell=tuple(requester.cell) if requester is not None else None,
                helper_cell=self.cell)
        except ValueError as exc:
            self._decline(msg, str(exc))
            return
        info = RequestInfo(msg.request_id, msg.requester_id, msg.description,
                           msg.conflict_description, tuple(msg.conflict_cell),
                           tuple(msg.required_capabilities), msg.requester_capabilities)
        distance = self.grid.distance(self.cell, tuple(msg.conflict_cell))
        profile = self._profile()
        regions = sorted(self.grid.regions)
        reasoner = self.reasoner

        def work() -> tuple[HelpAnswer, HelpStl | None]:
            answer = reasoner.can_help(info, profile, distance=distance, site=site)
            if not answer.can_help:
                return answer, None
            return answer, reasoner.help_stl(info, answer, profile, site=site,
                                             regions=regions)

        job = self._pricing[msg.requester_id] = _Pricing(msg)
        self._job = job
        try:
            self._think(work, lambda result: self._after_can_help(msg, site, distance,
                                                                  *result), "can_help")
        finally:
            self._job = None

    def _after_can_help(self, msg: RequestIn, site: HelpSite, distance: int | None,
                        answer: HelpAnswer, stl: HelpStl | None) -> None:
        self._log("can_help", request_id=msg.request_id, can_help=answer.can_help,
                  uses=list(answer.uses), reason=answer.reason, source=answer.source,
                  help_stl=stl.text if stl else "", stl_source=stl.source if stl else "",
                  stl_error=stl.error if stl else "")
        if not answer.can_help or stl is None:
            self._decline(msg, answer.reason or "cannot help", distance=distance)
            return
        if distance is None:
            self._decline(msg, f"cannot reach the conflict cell {list(site.help_cell)}")
            return
        start = self.cell
        spec = planning.planner_spec(self.cfg.tasks)
        regions = planning.site_regions(site)

        def planned(outcome: PlanOutcome | None, error: str, help_stl: str, source: str) -> None:
            if outcome is None or outcome.status != "optimal":
                status = outcome.status if outcome else "timeout"
                why = error or f"plan {status}: {outcome.message}"
                self._decline(msg, why, distance=distance,
                              plan_status=plan_status(status),
                              help_stl=help_stl, stl_source=source)
                return
            if source == "llm":
                problem = planning.validate_help_path(outcome.path, site, self.grid)
                if problem:
                    self._log("stl_fallback", request_id=msg.request_id, llm_stl=help_stl,
                              reason=problem, canonical=site.canonical_stl)
                    self._plan(start, spec, site.canonical_stl, regions,
                               "offer (canonical fallback)",
                               lambda o, e: planned(o, e, site.canonical_stl,
                                                    "template-fallback"))
                    return
            self._make_offer(msg, site, distance, answer, help_stl, source, start, outcome)

        self._plan(start, spec, stl.text, regions, "offer",
                   lambda o, e: planned(o, e, stl.text, stl.source))

    def _make_offer(self, msg: RequestIn, site: HelpSite, distance: int, answer: HelpAnswer,
                    help_stl: str, source: str, start: Cell, outcome: PlanOutcome) -> None:
        fields = {
            "request_id": msg.request_id, "helper_id": self.robot_id, "attempt": msg.attempt,
            "can_help": True, "offer_text": answer.offer_text,
            "capabilities_used": list(answer.uses), "helper_cell": start,
            "distance_to_conflict": int(distance), "help_stl": help_stl, "stl_source": source,
            "tau_help": int(outcome.tau_help), "tau_new": int(outcome.tau_new),
            "orig_makespan": int(outcome.orig_makespan), "new_makespan": int(outcome.makespan),
            "solve_seconds": float(outcome.solve_seconds), "plan_status": int(PlanStatus.OPTIMAL),
            "decline_reason": "", "plan": list(outcome.path),
            "help_regions": planning.site_regions(site),
            "_requester": msg.requester_id,
        }
        payload = OfferedHelp(msg.request_id, msg.requester_id, start, site, help_stl, source,
                              list(outcome.path))
        self.helper.record_answer(msg.request_id, msg.requester_id, msg.attempt, True, payload)
        if self.faults.hold_offers:
            self._held_offers.append(fields)
            self._log("test_offer_held", request_id=msg.request_id)
        elif self.faults.offer_delay > 0:
            self._after(self.faults.offer_delay, lambda: self._publish_offer(fields))
        else:
            self._publish_offer(fields)

    def _publish_offer(self, fields: dict) -> None:
        fields = dict(fields)
        requester = fields.pop("_requester")
        self._out.append(Publish("offer", requester, fields))
        self._log("offer", request_id=fields["request_id"], can_help=fields["can_help"],
                  attempt=fields["attempt"], tau_help=fields["tau_help"],
                  tau_new=fields["tau_new"], distance=fields["distance_to_conflict"],
                  help_stl=fields["help_stl"], stl_source=fields["stl_source"],
                  decline_reason=fields["decline_reason"])
        if fields["can_help"] and self.faults.crash_after_offer:
            # dead from now on: nothing more is processed, the process is killed once the
            # offer (and this event) had time to leave
            self.crashing = True
            self._log("test_crash", request_id=fields["request_id"])
            self._out.append(Crash(0.3))

    @staticmethod
    def _make_limiter(intake: IntakeConfig) -> KeyedLimiter:
        return KeyedLimiter(intake.rate, intake.burst, MAX_TRACKED_REQUESTERS)

    def _decline(self, msg: RequestIn, reason: str, *, distance: int | None = None,
                 plan_status: int = PlanStatus.NONE, help_stl: str = "",
                 stl_source: str = "") -> None:
        self.helper.record_answer(msg.request_id, msg.requester_id, msg.attempt, False)
        self._publish_offer({
            "request_id": msg.request_id, "helper_id": self.robot_id, "attempt": msg.attempt,
            "can_help": False, "offer_text": "", "capabilities_used": [],
            "helper_cell": self.cell,
            "distance_to_conflict": int(distance) if distance is not None else 0,
            "help_stl": help_stl, "stl_source": stl_source, "tau_help": 0, "tau_new": 0,
            "orig_makespan": 0, "new_makespan": 0, "solve_seconds": 0.0,
            "plan_status": int(plan_status), "decline_reason": reason, "plan": [],
            "help_regions": {}, "_requester": msg.requester_id})

    def on_confirmation(self, msg: ConfirmationIn, now: float) -> list[Effect]:
        self._now = now
        if self.crashing:
            return []
        if self.faults.drop_confirmations > 0:
            self.faults.drop_confirmations -= 1
            self._log("test_dropped_confirmation", request_id=msg.request_id,
                      sequence=msg.sequence, decision=msg.decision)
            return self._drain()
        unavailable = ""
        if msg.decision == Decision.ACCEPT and self.helper.holder() is None:
            unavailable = self.unavailable()
        reply = self.helper.on_confirmation(msg.request_id, msg.requester_id, msg.helper_id,
                                            msg.decision, msg.sequence, unavailable)
        self._log("confirmation_received", request_id=msg.request_id,
                  decision=Decision(msg.decision).name, sequence=msg.sequence,
                  reply=reply.kind.value, reason=reply.reason)
        if reply.kind is Reply.ACK:
            self._send_ack(reply)
            if reply.released_commitment:
                self._help_done = None
                self.current_request = ""
                self.status = RobotStatus.IDLE
                self._halt("help cancelled")
                self._plan_own("help cancelled")
        elif reply.kind is Reply.ADOPT:
            self._adopt_help(msg.request_id)
        return self._drain()

    def _adopt_help(self, request_id: str) -> None:
        payload: OfferedHelp | None = self.helper.payload(request_id)
        if not isinstance(payload, OfferedHelp):
            self._send_ack(self.helper.refuse(request_id, "the offer was forgotten"))
            return
        if payload.cell == self.cell:
            self._commit_help(payload, payload.path)
            return
        # moved since the offer: stop here and re-plan the same help task from this cell
        self._halt(f"re-plan for {request_id}")

        def then(outcome: PlanOutcome | None, error: str) -> None:
            if self.helper.pending != request_id:
                return                                # cancelled meanwhile
            if outcome is None or outcome.status != "optimal":
                why = error or f"re-plan {outcome.status}: {outcome.message}"
                self._send_ack(self.helper.refuse(request_id, why))
                self._plan_own("re-plan for help failed")
                return
            self._commit_help(payload, outcome.path)

        self._plan_help(payload, self.cell, then)

    def _plan_help(self, payload: OfferedHelp, start: Cell,
                   then: Callable[[PlanOutcome | None, str], None]) -> None:
        """Plan the help task of ``payload`` (with the own tasks) again, from ``start``."""
        self._plan(start, planning.planner_spec(self.cfg.tasks), payload.help_stl,
                   planning.site_regions(payload.site), f"re-plan for {payload.request_id}",
                   then)

    def _replan_committed_help(self, request_id: str) -> None:
        """Re-plan a committed help task from the world's cell; FAILED if that is impossible.

        The commitment stands (the requester already counts on it), so no second COMMITTED
        is sent; a help task that cannot be planned from here any more is reported FAILED,
        which makes the requester re-auction.
        """
        payload = self.helper.payload(request_id)
        if not isinstance(payload, OfferedHelp):
            self._fail_help(request_id, "the committed offer was forgotten")
            return
        start = self.cell

        def then(outcome: PlanOutcome | None, error: str) -> None:
            if self.helper.committed != request_id:
                return                                # completed or released meanwhile
            if outcome is None or outcome.status != "optimal":
                why = error or f"re-plan {outcome.status}: {outcome.message}"
                self._fail_help(request_id, why)
                return
            if self.cell != start:
                self._log("help_replan_stale", request_id=request_id, start=list(start),
                          cell=list(self.cell))
            self._adopt_help_path(payload, outcome.path)

        self._plan_help(payload, start, then)

    def _fail_help(self, request_id: str, why: str) -> None:
        self._log("help_failed", request_id=request_id, reason=why)
        self._help_done = None
        self._send_ack(self.helper.fail(why, self._now))
        self._back_to_own_tasks("help failed")

    def _adopt_help_path(self, payload: OfferedHelp, path: list[Cell]) -> None:
        """Adopt ``path`` as the plan of the help ``payload`` describes (carry steps, the step
        at which the help is done)."""
        own = planning.task_spec(self.cfg.tasks)
        joint = f"({payload.help_stl}) & ({own})" if own else payload.help_stl
        regions = dict(self.grid.regions)
        regions.update(planning.site_regions(payload.site))
        picks, places = planning.carry_steps(path, joint, regions)
        done = planning.help_done_step(path, payload.site)
        self.current_request = payload.request_id
        self._help_done = (payload.request_id, done) if done is not None else None
        self._adopt(path, status=RobotStatus.HELPING, picks=picks, places=places,
                    why=f"help {payload.request_id}")

    def _commit_help(self, payload: OfferedHelp, path: list[Cell]) -> None:
        reply = self.helper.commit(payload.request_id)
        self._adopt_help_path(payload, path)
        self._send_ack(reply)

    def _send_ack(self, reply: HelperReply, resent: bool = False) -> None:
        if reply.kind is not Reply.ACK or reply.result is None or not reply.requester_id:
            return
        self._out.append(Publish("ack", reply.requester_id, {
            "request_id": reply.request_id, "helper_id": self.robot_id,
            "requester_id": reply.requester_id, "result": int(reply.result),
            "sequence": int(reply.sequence), "reason": reply.reason}))
        self._log("ack", request_id=reply.request_id, result=reply.result.name,
                  sequence=reply.sequence, reason=reply.reason, resent=resent)

    def _check_help_done(self) -> None:
        if self._help_done is None or self.helper.committed is None:
            return
        request_id, step = self._help_done
        if request_id != self.helper.committed or self.plan_step < step:
            return
        self._help_done = None
        self._send_ack(self.helper.complete(self._now))
        self.status = RobotStatus.EXECUTING
        self.current_request = ""
        self._log("help_completed", request_id=request_id)
        self._state()

    # ================================================================= own plan and state

    def _reset_state(self) -> None:
        self.cell: Cell = (int(self.cfg.start_cell[0]), int(self.cfg.start_cell[1]))
        self.plan: list[Cell] = [self.cell]
        self.plan_step = 0
        self.pick_steps: list[int] = []
        self.place_steps: list[int] = []
        self.plan_revision += 1
        self.status = RobotStatus.IDLE
        self.carrying = False
        self.current_request = ""
        self._help_done = None

    def _rest_status(self, status: RobotStatus) -> RobotStatus:
        if self._blocking_request() is not None:
            return RobotStatus.BLOCKED
        if self.helper.committed is not None:
            return RobotStatus.HELPING
        return status

    def _back_to_own_tasks(self, why: str, *, only_if_still: bool = False) -> None:
        """A request or help is over: say so, then (re-)plan the own tasks from here."""
        self.current_request = ""
        self.status = RobotStatus.EXECUTING if len(self.plan) > 1 else RobotStatus.IDLE
        self._state()
        self._plan_own(why, only_if_still=only_if_still)

    def _plan_own(self, why: str, only_if_still: bool = False) -> None:
        """(Re-)plan the own tasks from the current cell and adopt the plan.

        Skipped while the robot holds a help commitment (the help plan contains its own tasks).
        ``only_if_still``: adopt only if the robot has not moved meanwhile (after help, a robot
        already moving along its old plan keeps it).
        """
        if self.helper.busy:
            self._log("own_plan_skipped", why=why, request_id=self.helper.holder())
            return
        spec = planning.task_spec(self.cfg.tasks)
        if not spec:
            if len(self.plan) > 1 or self.status not in (RobotStatus.IDLE, RobotStatus.BLOCKED):
                self._adopt([self.cell], status=self._rest_status(RobotStatus.IDLE),
                            why=f"{why}: no tasks")
            self._log("ready", why=why, revision=self.plan_revision, planned=False)
            return
        token = self._plan_token
        start = self.cell

        def then(outcome: PlanOutcome | None, error: str) -> None:
            if token != self._plan_token or self.helper.busy:
                return                        # a help plan (or a halt) came first
            if outcome is None or outcome.status != "optimal":
                self._log("planner_error", what="own tasks",
                          error=error or outcome.message,
                          status=outcome.status if outcome else "none")
                self._log("ready", why=why, revision=self.plan_revision, planned=False)
                return
            if only_if_still and self.cell != start:
                self._log("own_plan_stale", why=why, start=list(start), cell=list(self.cell))
                return
            picks, places = planning.carry_steps(outcome.path, spec, self.grid.regions)
            status = self._rest_status(RobotStatus.EXECUTING if len(outcome.path) > 1
                                       else RobotStatus.IDLE)
            self._adopt(outcome.path, status=status, picks=picks, places=places,
                        why=f"{why}: own tasks")
            self._log("ready", why=why, revision=self.plan_revision, planned=True)

        self._plan(start, spec, "", {}, "own tasks", then, wait=math.inf)

    def _adopt(self, path: Sequence[Cell], *, status: RobotStatus, picks: Sequence[int] = (),
               places: Sequence[int] = (), why: str) -> None:
        """Make ``path`` the robot's plan (plan[0] is its current cell) and publish it."""
        self._plan_token += 1
        self.plan = [tuple(c) for c in path] or [self.cell]
        self.plan_step = 0
        self.pick_steps = list(picks)
        self.place_steps = list(places)
        self.plan_revision += 1
        self.status = status
        self._log("plan_adopted", why=why, revision=self.plan_revision, status=status.value,
                  length=len(self.plan), picks=self.pick_steps, places=self.place_steps)
        self._state()

    def _halt(self, why: str) -> None:
        self._adopt([self.cell], status=self.status, why=f"halt: {why}")

    def snapshot(self) -> dict:
        """The robot's state as RobotState fields."""
        return {"robot_id": self.robot_id, "robot_type": self.cfg.robot_type,
                "capabilities": self.cfg.capabilities, "cell": self.cell,
                "busy": self.helper.committed is not None, "carrying": bool(self.carrying),
                "status": RobotStatus(self.status).value,
                "current_request_id": self.current_request,
                "task_specs": list(self.cfg.tasks), "plan": list(self.plan),
                "plan_step": int(self.plan_step), "pick_steps": list(self.pick_steps),
                "place_steps": list(self.place_steps), "plan_revision": int(self.plan_revision)}

    def _state(self) -> None:
        self._out.append(PublishState(self.snapshot()))

    def _profile(self) -> RobotProfile:
        return RobotProfile(self.robot_id, self.cfg.robot_type, self.cfg.capabilities,
                            self.cell)

    def _known_paths(self) -> list[list[Cell]]:
        """Remaining paths of the other robots (the helper's own plan is replaced anyway)."""
        return [list(r.plan[int(r.plan_step):]) or [tuple(r.cell)]
                for rid, r in self._world.items() if rid != self.robot_id]

    def _occupied(self) -> list[Cell]:
        return list(self._pallets) + [tuple(r.cell) for rid, r in self._world.items()
                                      if rid != self.robot_id]

    # ================================================================= plumbing

    def _plan(self, start: Cell, spec: str, help_spec: str, regions: dict, what: str,
              then: Callable[[PlanOutcome | None, str], None], wait: float | None = None
              ) -> None:
        token = next(self._tokens)
        self._pending[token] = self._checked(then, start, spec, help_spec, regions, what)
        self._count_for_job(token)
        self._out.append(CallPlanner(token, tuple(start), spec, help_spec, dict(regions), what,
                                     self.cfg.planner_wait if wait is None else wait))

    def _checked(self, then: Callable[[PlanOutcome | None, str], None], start: Cell,
                 spec: str, help_spec: str, regions: dict, what: str
                 ) -> Callable[[PlanOutcome | None, str], None]:
        """``then``, called with an 'error' outcome instead of a plan that fails the plan
        check: the planner's word is not taken for it (a second server under its name, a
        bug), and a failed check takes the path of any other planner error."""
        if not self.cfg.check_plans:
            return then
        start, regions = tuple(start), dict(regions)

        def checked(outcome: PlanOutcome | None, error: str) -> None:
            if outcome is not None and outcome.status == "optimal":
                problem = plan_check.check_plan(outcome, self.grid, start, spec, help_spec,
                                                regions)
                if problem:
                    self.plan_checks_failed += 1
                    reason = (plan_check.PLAN_CHECK_PREFIX + problem)[:300]
                    self._log("plan_check_failed", what=what, reason=reason,
                              start=list(start), length=len(outcome.path),
                              count=self.plan_checks_failed)
                    outcome = PlanOutcome("error", reason, [])
                    error = reason
            then(outcome, error)

        return checked

    def _think(self, work: Callable[[], Any], then: Callable[[Any], None], what: str) -> None:
        token = next(self._tokens)
        self._pending[token] = then
        self._count_for_job(token)
        self._out.append(Think(token, work, what))

    def _count_for_job(self, token: int) -> None:
        """A call made while a pricing's continuation runs belongs to that pricing."""
        if self._job is not None:
            self._job_of[token] = self._job
            self._job.calls += 1

    def _after(self, delay: float, action: Callable[[], None]) -> None:
        if len(self._scheduled) >= MAX_SCHEDULED:
            self._log("scheduler_full", dropped=True)
            return
        self._scheduled.append((self._now + delay, next(self._tokens), action))

    def _log(self, kind: str, **data: Any) -> None:
        self._out.append(Log(kind, data))

    def _drain(self) -> list[Effect]:
        out, self._out = self._out, []
        return out


def _final_config(session: SessionConfig) -> FinalConfig:
    return FinalConfig(interval=session.ack_timeout, backoff=session.backoff,
                       max_interval=session.max_ack_wait, max_sends=max(session.max_resends, 1) + 3)
