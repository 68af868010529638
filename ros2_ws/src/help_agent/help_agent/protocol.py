"""Core of the decentralised help protocol: offer selection, requester sessions, helper side.

Plain Python without rclpy, so every rule of the protocol is unit-tested without DDS or sleeps.
Time is injected: each call takes ``now`` (seconds on a monotonic clock supplied by the node)
and returns the actions the node must carry out (send a confirmation, re-broadcast a request,
report an event). The node never decides anything itself.

Exchange (paper Sec. III-A, made robust like a fleet dispatcher):

1. the requester broadcasts a request (``request_id``, ``attempt``) and opens a bidding window;
2. helpers answer with offers or declines; the window closes at its deadline, or early once
   every live robot has answered;
3. the requester ranks the feasible offers by strategy and sends ACCEPT to the best one,
   re-sending it with a growing back-off until the helper acknowledges;
4. COMMITTED ends the award (REJECT goes to every other offerer); REFUSED, or no answer after
   ``max_resends`` re-sends, moves the award to the next-best offer (CANCEL goes to the silent
   one so it cannot start late); no feasible offer left means a clear report and, optionally,
   a retry with ``attempt + 1``;
5. a commitment has a deadline (``tau_help`` steps of ``step_period`` plus ``commit_margin``,
   pushed on whenever the helper is seen making progress). Helper loss, the deadline or a
   FAILED ack re-auction the request (next attempt, the lost helper excluded until it is seen
   again); COMPLETED and FAILED are answered with CLOSE, and the helper re-sends them until
   CLOSE arrives.

Every message carries the request id, the attempt (offers) and a per-helper sequence number, so
duplicates and stale messages are recognised and ignored on both sides; a sequence number is
accepted only within ``SEQUENCE_WINDOW`` of the last one seen, so one forged huge number cannot
make every later genuine message look stale.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from help_common.constants import AckResult, Decision
from help_common.types import Offer

Cell = tuple[int, int]
#: A helper accepts a confirmation sequence only in (last, last + SEQUENCE_WINDOW].
SEQUENCE_WINDOW = 64
DistanceFn = Callable[[Cell, Cell], "float | int | None"]


class Strategy(StrEnum):
    """How the requester picks among feasible offers."""

    OPTIMAL = "optimal"   # argmin tau_help + tau_new (the paper's method)
    CLOSEST = "closest"   # nearest helper to x_c by shortest-path distance (baseline H1)
    FIRST = "first"       # first feasible offer to arrive (baseline H2)


STRATEGIES: tuple[str, ...] = tuple(s.value for s in Strategy)


def parse_strategy(value: str | Strategy) -> Strategy:
    """Strategy from its name, with a readable error for anything else."""
    if isinstance(value, Strategy):
        return value
    try:
        return Strategy(str(value).strip().lower())
    except ValueError:
        raise ValueError(
            f"unknown strategy {value!r}; expected one of {', '.join(STRATEGIES)}"
        ) from None


def _distance_of(offer: Offer, conflict_cell: Cell, distance: DistanceFn | None) -> float:
    value: float | int | None = None
    if distance is not None and offer.helper_cell is not None:
        value = distance(tuple(offer.helper_cell), tuple(conflict_cell))
    if value is None:
        value = offer.distance_to_conflict
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return math.inf
    return float(value)


def rank_offers(
    offers: Iterable[Offer],
    strategy: str | Strategy,
    conflict_cell: Cell,
    *,
    distance: DistanceFn | None = None,
    exclude: Iterable[str] = (),
) -> list[Offer]:
    """Feasible offers, best first, under ``strategy``; ties broken by helper id.

    ``distance`` (e.g. ``GridMap.distance``) gives the shortest-path distance helper -> x_c
    for ``closest``; without it the offer's own ``distance_to_conflict`` is used. Declines,
    offers of excluded helpers and helpers that cannot reach x_c under ``closest`` are dropped.
    """
    chosen = parse_strategy(strategy)
    excluded = set(exclude)
    feasible = [o for o in offers if o.can_help and o.helper_id not in excluded
                and o.tau_help >= 0 and o.tau_new >= 0]
    if chosen is Strategy.OPTIMAL:
        return sorted(feasible, key=lambda o: (o.cost, o.helper_id))
    if chosen is Strategy.CLOSEST:
        scored = [(_distance_of(o, conflict_cell, distance), o) for o in feasible]
        scored = [(d, o) for d, o in scored if d != math.inf]
        return [o for _, o in sorted(scored, key=lambda p: (p[0], p[1].helper_id))]
    return sorted(feasible, key=lambda o: (o.arrival, o.received_at, o.helper_id))


def select_offer(
    offers: Iterable[Offer],
    strategy: str | Strategy,
    conflict_cell: Cell,
    *,
    distance: DistanceFn | None = None,
    exclude: Iterable[str] = (),
) -> Offer | None:
    """The winning offer under ``strategy`` (None when no offer is feasible).

    Pure, so the Experiment-2 trial runner can re-decide recorded offers under every strategy.
    """
    ranked = rank_offers(offers, strategy, conflict_cell, distance=distance, exclude=exclude)
    return ranked[0] if ranked else None


def selection_reason(offer: Offer, strategy: str | Strategy, conflict_cell: Cell,
                     distance: DistanceFn | None = None) -> str:
    """Readable reason for an award, carried in the confirmation."""
    chosen = parse_strategy(strategy)
    if chosen is Strategy.OPTIMAL:
        return (f"least tau_help + tau_new ({offer.tau_help} + {offer.tau_new} = {offer.cost})")
    if chosen is Strategy.CLOSEST:
        d = _distance_of(offer, conflict_cell, distance)
        return f"nearest to the conflict cell ({int(d)} steps)"
    return f"first feasible offer to arrive (#{offer.arrival + 1})"


# --------------------------------------------------------------------------- requester side


class Phase(StrEnum):
    """Where a requester session stands."""

    COLLECTING = "collecting"     # bidding window open
    AWARDING = "awarding"         # ACCEPT sent, waiting for the helper's ack
    COMMITTED = "committed"       # a helper committed; waiting for it to finish
    COMPLETED = "completed"       # the helper reported the task done
    RETRY_WAIT = "retry_wait"     # no feasible offer; re-broadcast scheduled
    FAILED = "failed"             # no feasible offer and no retries left
    CANCELLED = "cancelled"       # the requester withdrew


@dataclass(frozen=True)
class SessionConfig:
    """Timing and selection knobs of one requester session (node parameters)."""

    strategy: Strategy = Strategy.OPTIMAL
    bidding_window: float = 2.0   # seconds the window stays open at most
    ack_timeout: float = 0.5      # wait for an ack before the first re-send
    backoff: float = 1.5          # each further wait is this much longer ...
    max_ack_wait: float = 4.0     # ... but never longer than this
    max_resends: int = 5          # re-sends of an ACCEPT before the helper counts as gone
    max_attempts: int = 1         # broadcasts in all (1 = no retry after a failed round)
    retry_delay: float = 2.0      # pause before a retry broadcast
    step_period: float = 1.0      # seconds per plan step (commitment deadline)
    commit_margin: float = 20.0   # seconds added to a commitment's expected duration
    max_reauctions: int = 3       # re-auctions after lost commitments before giving up

    def __post_init__(self) -> None:
        object.__setattr__(self, "strategy", parse_strategy(self.strategy))
        for name in ("bidding_window", "ack_timeout", "max_ack_wait", "retry_delay",
                     "step_period", "commit_margin"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.backoff < 1.0:
            raise ValueError(f"backoff must be >= 1, got {self.backoff!r}")
        if self.max_resends < 0 or self.max_attempts < 1 or self.max_reauctions < 0:
            raise ValueError("max_resends, max_reauctions must be >= 0 and max_attempts >= 1")

    def commitment_seconds(self, tau_help: int) -> float:
        """How long a commitment of ``tau_help`` steps may go without progress."""
        return max(int(tau_help), 1) * self.step_period + self.commit_margin


@dataclass(frozen=True)
class SendConfirmation:
    """Action: publish a HelpConfirmation to ``helper_id``'s inbox."""

    helper_id: str
    decision: Decision
    sequence: int
    reason: str
    strategy: str


@dataclass(frozen=True)
class Rebroadcast:
    """Action: broadcast the request again with this attempt number."""

    attempt: int


@dataclass(frozen=True)
class SessionEvent:
    """Action: report something (structured log and events topic)."""

    kind: str
    text: str
    data: dict = field(default_factory=dict)


Action = SendConfirmation | Rebroadcast | SessionEvent


class RequesterSession:
    """State machine of one help request, seen from the robot that asked."""

    def __init__(
        self,
        request_id: str,
        requester_id: str,
        conflict_cell: Cell,
        *,
        now: float,
        config: SessionConfig | None = None,
        expected_helpers: Iterable[str] = (),
        distance: DistanceFn | None = None,
    ) -> None:
        self.request_id = request_id
        self.requester_id = requester_id
        self.conflict_cell: Cell = (int(conflict_cell[0]), int(conflict_cell[1]))
        self.config = config or SessionConfig()
        self.distance = distance
        self.attempt = 0
        self.phase = Phase.COLLECTING
        self.opened_at = now
        self.deadline = now + self.config.bidding_window
        self.expected: set[str] = set(expected_helpers) - {requester_id}
        self._graph: set[str] = set(self.expected)   # the last live view (re-appearances)
        self.offers: dict[str, Offer] = {}
        self.tried: list[str] = []                # helpers awarded so far, in order
        self.awardee: str | None = None
        self.winner: str | None = None
        self.committed_at: float | None = None
        self.commit_deadline = math.inf
        self.excluded: set[str] = set()           # lost or failed helpers, not awarded again
        self.lost: set[str] = set()               # helpers that left the graph
        self.reauctions = 0
        self._rounds = 1                          # broadcasts since the last (re-)auction
        self._resends = 0
        self._next_resend = math.inf
        self._retry_at = math.inf
        self._sequence: dict[str, int] = {}       # next sequence per helper
        self._decided: set[str] = set()           # helpers that got their final REJECT
        self._arrivals = 0

    # ----------------------------------------------------------------- inputs

    @property
    def active(self) -> bool:
        """Whether the session still needs ticks (has something to wait for)."""
        return self.phase in (Phase.COLLECTING, Phase.AWARDING, Phase.RETRY_WAIT,
                              Phase.COMMITTED)

    @property
    def blocking(self) -> bool:
        """Whether the requester still waits for this request to be resolved."""
        return self.phase not in (Phase.COMPLETED, Phase.CANCELLED)

    def update_expected(self, live_robots: Iterable[str], now: float) -> list[Action]:
        """Refresh the set of live robots whose answers close the window early; a helper lost
        earlier that is live again may be awarded again."""
        live = set(live_robots) - {self.requester_id}
        back = self.lost & (live - self._graph)   # left the graph and came back
        self._graph = set(live)                   # a copy: expected shrinks on its own
        self.lost -= back
        self.excluded -= back
        self.expected = live
        return self._maybe_close_early(now)

    def on_progress(self, helper_id: str, now: float) -> list[Action]:
        """The committed helper was seen moving along its plan: push its deadline on."""
        if self.phase is not Phase.COMMITTED or helper_id != self.winner:
            return []
        offer = self.offers.get(helper_id)
        self.commit_deadline = max(self.commit_deadline, now + self.config.commitment_seconds(
            offer.tau_help if offer else 1))
        return []

    def on_offer(self, offer: Offer, now: float) -> list[Action]:
        """An offer or decline arrived on the requester's inbox."""
        if offer.request_id != self.request_id:
            return [self._ignored("offer for another request", offer.helper_id,
                                  other_request=offer.request_id)]
        if offer.helper_id == self.requester_id:
            return [self._ignored("offer from the requester itself", offer.helper_id)]
        if offer.attempt != self.attempt:
            return [self._ignored(f"offer for attempt {offer.attempt} (now {self.attempt})",
                                  offer.helper_id)]
        if offer.helper_id in self.offers:
            return [self._ignored("duplicate offer", offer.helper_id)]
        offer = dataclasses.replace(offer, arrival=self._arrivals, received_at=now)
        self._arrivals += 1
        self.offers[offer.helper_id] = offer
        actions: list[Action] = [SessionEvent(
            "offer" if offer.can_help else "decline",
            (f"{offer.helper_id} offers tau_help={offer.tau_help} tau_new={offer.tau_new}"
             if offer.can_help else f"{offer.helper_id} declines: {offer.decline_reason}"),
            {"helper_id": offer.helper_id, "can_help": offer.can_help,
             "tau_help": offer.tau_help, "tau_new": offer.tau_new,
             "arrival": offer.arrival, "phase": self.phase.value},
        )]
        if self.phase is Phase.COLLECTING:
            actions += self._maybe_close_early(now)
        elif not offer.can_help:
            pass
        elif self.phase is Phase.AWARDING:
            pass                                  # kept as a candidate for the next-best
        elif self.phase in (Phase.RETRY_WAIT, Phase.FAILED):
            self._retry_at = math.inf
            actions += self._award_next(now, late=True)
        else:                                     # committed, completed or cancelled
            actions.append(self._reject(offer.helper_id, "arrived after the award"))
        return actions

    def on_ack(self, helper_id: str, result: AckResult | int, sequence: int, reason: str,
               now: float, request_id: str | None = None) -> list[Action]:
        """A helper answered a confirmation."""
        if request_id is not None and request_id != self.request_id:
            return [self._ignored("ack for another request", helper_id,
                                  other_request=request_id)]
        result = AckResult(result)
        if result is AckResult.RELEASED:
            return []
        if sequence >= self._sequence.get(helper_id, 0):
            return [self._ignored(f"{result.name} answering sequence {sequence}, never sent",
                                  helper_id)]
        if result in (AckResult.COMPLETED, AckResult.FAILED):
            return self._on_final(helper_id, result, reason, now)
        if helper_id != self.awardee and helper_id != self.winner:
            if result is AckResult.COMMITTED:
                # A helper we gave up on woke up: make sure it does not start late.
                return [self._confirm(helper_id, Decision.CANCEL,
                                      "award withdrawn: no acknowledgement in time")]
            return [self._ignored(f"{result.name} from a helper that holds no award", helper_id)]
        if result is AckResult.COMMITTED:
            if self.phase is not Phase.AWARDING:
                return [self._ignored("duplicate COMMITTED", helper_id)]
            self.phase = Phase.COMMITTED
            self.winner = helper_id
            self.committed_at = now
            self.commit_deadline = now + self.config.commitment_seconds(
                self.offers[helper_id].tau_help)
            self._next_resend = math.inf
            actions: list[Action] = [SessionEvent(
                "committed", f"{helper_id} committed to {self.request_id}",
                {"helper_id": helper_id, "sequence": sequence,
                 "latency": now - self.opened_at, "attempt": self.attempt},
            )]
            for other in sorted(self.offers):
                if other != helper_id and self.offers[other].can_help:
                    actions.append(self._reject(other, f"offer of {helper_id} was chosen"))
            return actions
        # REFUSED
        if self.phase is not Phase.AWARDING or helper_id != self.awardee:
            return [self._ignored("REFUSED from a helper that holds no pending award",
                                  helper_id)]
        events: list[Action] = [SessionEvent(
            "refused", f"{helper_id} refused: {reason}",
            {"helper_id": helper_id, "reason": reason})]
        return events + self._award_next(now)

    def _on_final(self, helper_id: str, result: AckResult, reason: str,
                  now: float) -> list[Action]:
        """COMPLETED or FAILED: always answered with CLOSE (it is re-sent until then)."""
        close = self._confirm(helper_id, Decision.CLOSE, f"{result.name} acknowledged")
        holds = (self.phase is Phase.COMMITTED and helper_id == self.winner) or (
            self.phase is Phase.AWARDING and helper_id == self.awardee)
        if not holds:
            return [close, self._ignored(f"{result.name} from a helper that holds no award",
                                         helper_id)]
        if result is AckResult.COMPLETED:
            if self.phase is Phase.AWARDING:      # the COMMITTED ack was lost
                self.winner = helper_id
                self.committed_at = now
            self.phase = Phase.COMPLETED
            self._next_resend = math.inf
            self.commit_deadline = math.inf
            return [close, SessionEvent("completed", f"{helper_id} completed the help task",
                                        {"helper_id": helper_id,
                                         "latency": now - self.opened_at})]
        return [close, SessionEvent("helper_failed", f"{helper_id} gave up: {reason}",
                                    {"helper_id": helper_id, "reason": reason})
                ] + self._reauction(helper_id, f"{helper_id} failed: {reason}", now)

    def helper_lost(self, helper_id: str, now: float) -> list[Action]:
        """A robot left the graph: stop waiting for it; re-auction a commitment it held."""
        self.expected.discard(helper_id)
        if self.phase in (Phase.AWARDING, Phase.COMMITTED):
            self.lost.add(helper_id)
        if self.phase is Phase.AWARDING and helper_id == self.awardee:
            self.excluded.add(helper_id)
            return [SessionEvent("helper_lost", f"{helper_id} went offline before acking",
                                 {"helper_id": helper_id})] + self._award_next(now)
        if self.phase is Phase.COMMITTED and helper_id == self.winner:
            return [SessionEvent("helper_lost", f"{helper_id} went offline after committing",
                                 {"helper_id": helper_id, "committed": True})
                    ] + self._reauction(helper_id, f"{helper_id} went offline", now)
        if self.phase is Phase.COLLECTING:
            return self._maybe_close_early(now)
        return []

    def cancel(self, reason: str) -> list[Action]:
        """The requester withdraws (reset, conflict gone): free whoever holds the award."""
        actions: list[Action] = []
        holder = self.awardee if self.phase is Phase.AWARDING else self.winner
        if holder is not None and self.phase in (Phase.AWARDING, Phase.COMMITTED):
            actions.append(self._confirm(holder, Decision.CANCEL, reason))
        self.phase = Phase.CANCELLED
        self._next_resend = self._retry_at = self.commit_deadline = math.inf
        actions.append(SessionEvent("cancelled", reason, {}))
        return actions

    def _reauction(self, helper_id: str, why: str, now: float) -> list[Action]:
        """A commitment was lost: broadcast the next attempt without that helper."""
        self.excluded.add(helper_id)
        self.winner = self.awardee = None
        self.commit_deadline = math.inf
        self._next_resend = math.inf
        if self.reauctions >= self.config.max_reauctions:
            self.phase = Phase.FAILED
            return [SessionEvent("no_feasible_offer",
                                 f"{self.request_id}: {why}; no re-auction left "
                                 f"({self.reauctions} done)",
                                 {"declines": {}, "not_committed": [helper_id], "silent": [],
                                  "attempt": self.attempt, "will_retry": False})]
        self.reauctions += 1
        self._rounds = 1
        return [SessionEvent("reauction", f"re-auctioning {self.request_id}: {why}",
                             {"attempt": self.attempt + 1, "excluded": sorted(self.excluded),
                              "reauctions": self.reauctions})] + self._new_round(now)

    def _new_round(self, now: float) -> list[Action]:
        self.attempt += 1
        self.phase = Phase.COLLECTING
        self.deadline = now + self.config.bidding_window
        self.offers.clear()
        self.tried.clear()
        self._decided.clear()
        self._arrivals = 0
        self._retry_at = math.inf
        return [Rebroadcast(self.attempt)]

    def tick(self, now: float) -> list[Action]:
        """Advance timers: close the window, re-send an ACCEPT, time out, retry."""
        if self.phase is Phase.COLLECTING and now >= self.deadline:
            return self._close(now, "bidding window elapsed")
        if self.phase is Phase.COMMITTED and now >= self.commit_deadline:
            helper = self.winner or ""
            return [SessionEvent("commitment_timeout",
                                 f"{helper} made no progress before its deadline",
                                 {"helper_id": helper}),
                    self._confirm(helper, Decision.CANCEL, "commitment deadline passed")
                    ] + self._reauction(helper, f"{helper} missed its deadline", now)
        if self.phase is Phase.AWARDING and now >= self._next_resend:
            assert self.awardee is not None
            if self._resends >= self.config.max_resends:
                helper = self.awardee
                actions: list[Action] = [
                    SessionEvent("helper_timeout",
                                 f"{helper} did not acknowledge after {self._resends} re-sends",
                                 {"helper_id": helper}),
                    self._confirm(helper, Decision.CANCEL, "no acknowledgement in time"),
                ]
                return actions + self._award_next(now)
            self._resends += 1
            self._schedule_resend(now)
            offer = self.offers[self.awardee]
            return [self._confirm(self.awardee, Decision.ACCEPT,
                                  selection_reason(offer, self.config.strategy,
                                                   self.conflict_cell, self.distance))]
        if self.phase is Phase.RETRY_WAIT and now >= self._retry_at:
            self._rounds += 1
            return [SessionEvent("retry", f"re-broadcasting {self.request_id}",
                                 {"attempt": self.attempt + 1})] + self._new_round(now)
        return []

    def next_deadline(self) -> float | None:
        """Earliest time at which ``tick`` has something to do."""
        if self.phase is Phase.COLLECTING:
            return self.deadline
        if self.phase is Phase.AWARDING:
            return self._next_resend
        if self.phase is Phase.RETRY_WAIT:
            return self._retry_at
        if self.phase is Phase.COMMITTED:
            return self.commit_deadline
        return None

    # ----------------------------------------------------------------- internals

    def ranking(self) -> list[Offer]:
        """Feasible offers not yet tried, best first."""
        return rank_offers(self.offers.values(), self.config.strategy, self.conflict_cell,
                           distance=self.distance, exclude=[*self.tried, *self.excluded])

    def _maybe_close_early(self, now: float) -> list[Action]:
        waiting_for = self.expected - self.excluded     # a lost helper will not answer
        if self.phase is not Phase.COLLECTING or not waiting_for:
            return []
        if waiting_for <= set(self.offers):
            return self._close(now, "every live robot answered")
        return []

    def _close(self, now: float, why: str) -> list[Action]:
        feasible = sum(1 for o in self.offers.values() if o.can_help)
        event = SessionEvent(
            "window_closed", f"bidding window closed: {why}",
            {"offers": feasible, "declines": len(self.offers) - feasible,
             "answered": sorted(self.offers), "waited": now - self.opened_at,
             "attempt": self.attempt},
        )
        return [event] + self._award_next(now)

    def _award_next(self, now: float, late: bool = False) -> list[Action]:
        ranked = self.ranking()
        if not ranked:
            return self._no_offer(now)
        best = ranked[0]
        self.awardee = best.helper_id
        self.tried.append(best.helper_id)
        self.phase = Phase.AWARDING
        self._resends = 0
        self._schedule_resend(now)
        reason = selection_reason(best, self.config.strategy, self.conflict_cell, self.distance)
        return [
            SessionEvent(
                "awarded", f"awarding {self.request_id} to {best.helper_id}: {reason}",
                {"helper_id": best.helper_id, "strategy": self.config.strategy.value,
                 "ranking": [o.helper_id for o in ranked], "late": late,
                 "tau_help": best.tau_help, "tau_new": best.tau_new},
            ),
            self._confirm(best.helper_id, Decision.ACCEPT, reason),
        ]

    def _no_offer(self, now: float) -> list[Action]:
        self.awardee = None
        declines = {h: (o.decline_reason or "declined") for h, o in sorted(self.offers.items())
                    if not o.can_help}
        failed = list(self.tried)
        parts = [f"{h}: {r}" for h, r in declines.items()]
        parts += [f"{h}: awarded but did not commit" for h in failed]
        silent = sorted(self.expected - set(self.offers))
        parts += [f"{h}: no answer" for h in silent]
        text = (f"no feasible offer for {self.request_id} (attempt {self.attempt}): "
                + ("; ".join(parts) if parts else "nobody answered"))
        retry = self._rounds < self.config.max_attempts
        self.phase = Phase.RETRY_WAIT if retry else Phase.FAILED
        self._retry_at = now + self.config.retry_delay if retry else math.inf
        self._next_resend = math.inf
        return [SessionEvent("no_feasible_offer", text,
                             {"declines": declines, "not_committed": failed,
                              "silent": silent, "attempt": self.attempt, "will_retry": retry})]

    def _schedule_resend(self, now: float) -> None:
        wait = self.config.ack_timeout * (self.config.backoff ** self._resends)
        self._next_resend = now + min(wait, self.config.max_ack_wait)

    def _confirm(self, helper_id: str, decision: Decision, reason: str) -> SendConfirmation:
        sequence = self._sequence.get(helper_id, 0)
        self._sequence[helper_id] = sequence + 1
        return SendConfirmation(helper_id, decision, sequence, reason,
                                self.config.strategy.value)

    def _reject(self, helper_id: str, reason: str) -> SendConfirmation:
        self._decided.add(helper_id)
        return self._confirm(helper_id, Decision.REJECT, reason)

    def _ignored(self, why: str, helper_id: str, **data: Any) -> SessionEvent:
        return SessionEvent("ignored", f"ignored {why} from {helper_id}",
                            {"helper_id": helper_id, **data})


# --------------------------------------------------------------------------- helper side


class Reply(StrEnum):
    """What the helper node must do with a confirmation."""

    ACK = "ack"           # publish an ack with ``result``
    ADOPT = "adopt"       # validate/re-plan, then call commit() or refuse()
    IGNORE = "ignore"     # duplicate, stale or misrouted: do nothing


@dataclass(frozen=True)
class HelperReply:
    """The helper core's answer to a confirmation (or to commit/refuse/complete)."""

    kind: Reply
    request_id: str = ""
    requester_id: str = ""
    result: AckResult | None = None
    sequence: int = 0
    reason: str = ""
    released_commitment: bool = False   # a CANCEL freed an adopted plan: restore own tasks


@dataclass
class _Answer:
    requester_id: str
    attempt: int
    can_help: bool
    payload: Any = None
    last_sequence: int = -1
    last_reply: HelperReply | None = None
    finished: AckResult | None = None   # COMPLETED / FAILED: this job can never be re-adopted


@dataclass
class _Final:
    reply: HelperReply
    next_at: float
    sends: int = 1


@dataclass(frozen=True)
class FinalConfig:
    """How a helper re-sends COMPLETED / FAILED until the requester answers CLOSE."""

    interval: float = 0.5
    backoff: float = 1.5
    max_interval: float = 4.0
    max_sends: int = 8


class HelperState:
    """The helper's side: which requests it answered and its single help commitment."""

    def __init__(self, robot_id: str, *, memory: int = 512,
                 finals: FinalConfig | None = None) -> None:
        self.robot_id = robot_id
        self._memory = memory
        self._answers: OrderedDict[str, _Answer] = OrderedDict()
        self._finals: dict[str, _Final] = {}     # COMPLETED/FAILED awaiting CLOSE
        self.final_config = finals or FinalConfig()
        self.committed: str | None = None       # request id of the adopted help
        self.pending: str | None = None         # request id being validated for adoption

    def __len__(self) -> int:
        return len(self._answers)

    @property
    def busy(self) -> bool:
        """Committed (or about to commit) to a help task."""
        return self.committed is not None or self.pending is not None

    def holder(self) -> str | None:
        """Request id that holds this robot, if any."""
        return self.committed or self.pending

    def requester_of(self, request_id: str) -> str:
        answer = self._answers.get(request_id)
        return answer.requester_id if answer else ""

    def payload(self, request_id: str) -> Any:
        """What the node stored with its answer (the offer message, the plan)."""
        answer = self._answers.get(request_id)
        return answer.payload if answer else None

    def is_new_request(self, request_id: str, attempt: int, requester_id: str) -> bool:
        """True for a request (or retry) this robot has not answered yet.

        Own requests, DDS duplicates and re-deliveries of an attempt already answered are
        False; a retry (higher attempt) is True, since circumstances may have changed.
        """
        if requester_id == self.robot_id or not request_id:
            return False
        answer = self._answers.get(request_id)
        return answer is None or attempt > answer.attempt

    def record_answer(self, request_id: str, requester_id: str, attempt: int, can_help: bool,
                      payload: Any = None) -> None:
        """Remember the offer/decline this robot sent, to judge a later ACCEPT."""
        previous = self._answers.pop(request_id, None)
        answer = _Answer(requester_id, attempt, can_help, payload)
        if previous is not None:
            answer.last_sequence = previous.last_sequence
            answer.finished = previous.finished
            if previous.finished is not None:
                answer.can_help = False
        self._answers[request_id] = answer
        while len(self._answers) > self._memory:
            oldest = next(iter(self._answers))
            if oldest in (self.committed, self.pending):
                self._answers.move_to_end(oldest)
                continue
            self._answers.popitem(last=False)

    def reserve(self, request_id: str, requester_id: str, attempt: int) -> None:
        """Mark a request as being answered (planning in flight) so duplicates are ignored."""
        if request_id not in self._answers:
            self.record_answer(request_id, requester_id, attempt, can_help=False)
        else:
            self._answers[request_id].attempt = attempt

    def on_confirmation(self, request_id: str, requester_id: str, helper_id: str,
                        decision: Decision | int, sequence: int,
                        unavailable: str = "") -> HelperReply:
        """Judge a confirmation from a requester (``unavailable``: why this robot cannot take a
        help task right now, re-checked on every ACCEPT)."""
        if helper_id and helper_id != self.robot_id:
            return HelperReply(Reply.IGNORE, request_id, requester_id,
                               reason=f"addressed to {helper_id}")
        decision = Decision(decision)
        answer = self._answers.get(request_id)
        if answer is not None and answer.requester_id and answer.requester_id != requester_id:
            return HelperReply(Reply.IGNORE, request_id, requester_id,
                               reason="requester does not match the request")
        if answer is not None:
            if sequence <= answer.last_sequence:
                return HelperReply(Reply.IGNORE, request_id, requester_id,
                                   reason=f"stale or duplicate sequence {sequence}")
            if sequence > answer.last_sequence + SEQUENCE_WINDOW:
                return HelperReply(Reply.IGNORE, request_id, requester_id,
                                   reason=f"sequence {sequence} jumps beyond the window")
            answer.last_sequence = sequence
        if decision is Decision.CLOSE:
            closed = self._finals.pop(request_id, None)
            return HelperReply(Reply.IGNORE, request_id, requester_id, sequence=sequence,
                               reason="exchange closed" if closed else "nothing to close")
        reply = self._decide(request_id, requester_id, decision, sequence, answer,
                             unavailable)
        if answer is not None and reply.kind is Reply.ACK:
            answer.last_reply = reply
        return reply

    def _decide(self, request_id: str, requester_id: str, decision: Decision, sequence: int,
                answer: _Answer | None, unavailable: str = "") -> HelperReply:
        def ack(result: AckResult, reason: str = "", released: bool = False) -> HelperReply:
            return HelperReply(Reply.ACK, request_id, requester_id, result, sequence, reason,
                               released)

        if decision is Decision.ACCEPT:
            if self.committed == request_id:
                return ack(AckResult.COMMITTED, "already committed (re-ack)")
            if self.pending == request_id:
                return HelperReply(Reply.IGNORE, request_id, requester_id, sequence=sequence,
                                   reason="adoption in progress")
            if answer is not None and answer.finished is not None:
                return ack(answer.finished, "this help task is already over (re-ack)")
            holder = self.holder()
            if holder is not None:
                other = self.requester_of(holder)
                return ack(AckResult.REFUSED,
                           f"already committed to {holder}" + (f" of {other}" if other else ""))
            if answer is None:
                return ack(AckResult.REFUSED, "no offer was made for this request")
            if not answer.can_help:
                return ack(AckResult.REFUSED, "this robot declined the request")
            if unavailable:
                return ack(AckResult.REFUSED, unavailable)
            self.pending = request_id
            return HelperReply(Reply.ADOPT, request_id, requester_id, None, sequence)
        released = self.holder() == request_id
        if released:
            self.committed = None
            self.pending = None
        if answer is not None:
            answer.can_help = False               # a later ACCEPT for this request is stale
        if decision is Decision.REJECT:
            return ack(AckResult.RELEASED, "offer rejected", released)
        return ack(AckResult.RELEASED, "award cancelled", released)

    def commit(self, request_id: str) -> HelperReply:
        """The node adopted the plan: answer COMMITTED to the latest confirmation."""
        if self.pending != request_id:
            return HelperReply(Reply.IGNORE, request_id, reason="no adoption pending")
        self.pending = None
        self.committed = request_id
        return self._final(request_id, AckResult.COMMITTED, "adopted the updated plan")

    def refuse(self, request_id: str, reason: str) -> HelperReply:
        """The node could not adopt (re-plan failed, planner down): answer REFUSED."""
        if self.pending != request_id:
            return HelperReply(Reply.IGNORE, request_id, reason="no adoption pending")
        self.pending = None
        answer = self._answers.get(request_id)
        if answer is not None:
            answer.can_help = False
        return self._final(request_id, AckResult.REFUSED, reason)

    def complete(self, now: float = 0.0) -> HelperReply:
        """The help task was carried out: tell the requester (re-sent until CLOSE), become
        free, and never adopt this job again."""
        request_id = self.committed
        if request_id is None:
            return HelperReply(Reply.IGNORE, reason="no commitment")
        self.committed = None
        return self._finish(request_id, AckResult.COMPLETED, "help task carried out", now)

    def fail(self, reason: str, now: float = 0.0) -> HelperReply:
        """The robot gives up the help it holds (reset, shutdown): FAILED to the requester."""
        request_id = self.holder()
        if request_id is None:
            return HelperReply(Reply.IGNORE, reason="no commitment")
        self.committed = self.pending = None
        return self._finish(request_id, AckResult.FAILED, reason, now)

    def release_if_requester(self, requester_id: str) -> str | None:
        """The requester left: drop the commitment held for it (its request id, else None)."""
        holder = self.holder()
        if holder is None or self.requester_of(holder) != requester_id:
            return None
        self.committed = self.pending = None
        answer = self._answers.get(holder)
        if answer is not None:
            answer.finished = AckResult.FAILED
            answer.can_help = False
        self._finals.pop(holder, None)
        return holder

    def forget_finals_of(self, requester_id: str) -> None:
        """Stop re-sending to a requester that left."""
        for rid in [r for r, f in self._finals.items() if f.reply.requester_id == requester_id]:
            del self._finals[rid]

    def tick(self, now: float) -> tuple[list[HelperReply], list[HelperReply]]:
        """Finals due for a re-send, and finals given up (never CLOSEd after max_sends)."""
        due: list[HelperReply] = []
        given_up: list[HelperReply] = []
        cfg = self.final_config
        for rid, final in list(self._finals.items()):
            if now < final.next_at:
                continue
            if final.sends >= cfg.max_sends:
                given_up.append(final.reply)
                del self._finals[rid]
                continue
            final.sends += 1
            wait = min(cfg.interval * cfg.backoff ** (final.sends - 1), cfg.max_interval)
            final.next_at = now + wait
            due.append(final.reply)
        return due, given_up

    @property
    def unclosed(self) -> list[str]:
        """Request ids whose COMPLETED / FAILED still awaits its CLOSE."""
        return sorted(self._finals)

    def release_all(self) -> None:
        """Forget everything (robot reset), re-sends of finals included."""
        self._answers.clear()
        self._finals.clear()
        self.committed = self.pending = None

    def keep_final(self, reply: HelperReply, now: float) -> None:
        """Re-send ``reply`` (a FAILED sent before a reset) until CLOSE, after a release_all."""
        if reply.kind is Reply.ACK and reply.request_id:
            self._finals[reply.request_id] = _Final(reply, now + self.final_config.interval)

    def _finish(self, request_id: str, result: AckResult, reason: str,
                now: float) -> HelperReply:
        answer = self._answers.get(request_id)
        if answer is not None:
            answer.finished = result
            answer.can_help = False
        reply = self._final(request_id, result, reason)
        self._finals[request_id] = _Final(reply, now + self.final_config.interval)
        return reply

    def _final(self, request_id: str, result: AckResult, reason: str) -> HelperReply:
        answer = self._answers.get(request_id)
        sequence = max(answer.last_sequence, 0) if answer else 0
        reply = HelperReply(Reply.ACK, request_id, self.requester_of(request_id), result,
                            sequence, reason)
        if answer is not None:
            answer.last_reply = reply
        return reply

