"""Admission of other robots' help requests on the plain core (issue #27, floods).

One helper agent, a fake clock and planner calls held by the test (the planner is "slow"): a
flood of one requester's requests is rate-limited, at most one of its requests is priced at a
time (a newer one supersedes), the pricings in all are bounded ("busy" declines), every drop
is counted and reported once per requester per minute, and a genuine requester's request is
still priced and offered while the flood goes on.
"""

from __future__ import annotations

import pytest

from help_agent import planning
from help_agent.reasoning import make_reasoner
from help_agent.robot_agent import (
    AgentConfig,
    CallPlanner,
    IntakeConfig,
    Log,
    PlanOutcome,
    Publish,
    RequestIn,
    RobotAgent,
    Think,
)
from stl_planner.gridmap import GridMap, default_map_path

GRID = GridMap.load(default_map_path())
X_C = (7, 4)


class Helper:
    """forklift_1 with held planner calls; reasoning runs inline (template backend)."""

    def __init__(self, intake: IntakeConfig | None = None) -> None:
        extra: dict = {"intake": intake} if intake else {}
        if "check_plans" in AgentConfig.__dataclass_fields__:
            extra["check_plans"] = False         # the stand-in planner answers no real plans
        cfg = AgentConfig(robot_id="forklift_1", robot_type="forklift", start_cell=(7, 9),
                          capabilities="can navigate; can lift pallets", **extra)
        self.now = 0.0
        self.agent = RobotAgent(cfg, GRID, make_reasoner("template"), now=0.0, nonce="n")
        self.calls: list[CallPlanner] = []
        self.events: list[dict] = []
        self.published: list[Publish] = []
        self.run(self.agent.start(self.now))
        self.answer_all()                       # the own-task plan at start
        self.published.clear()
        self.events.clear()
        self.run(self.agent.on_peers(["mobile_1", "mobile_2", "mobile_9"], self.now))

    def run(self, effects: list) -> None:
        for effect in effects:
            if isinstance(effect, Log):
                self.events.append({"event": effect.kind, **effect.data})
            elif isinstance(effect, Publish):
                self.published.append(effect)
            elif isinstance(effect, CallPlanner):
                self.calls.append(effect)
            elif isinstance(effect, Think):
                self.run(self.agent.on_thought(effect.token, effect.work(), "", self.now))

    def answer_all(self) -> int:
        """Answer every held planner call (as the planner would); how many there were."""
        n = 0
        while self.calls:
            call = self.calls.pop(0)
            n += 1
            if call.help_spec:
                drop = tuple(call.regions[planning.DROP_REGION][0])
                outcome = PlanOutcome("optimal", "", [call.start, X_C, drop], 2, 1, 4, 1, 0.01)
            else:
                outcome = PlanOutcome("optimal", "", [call.start, call.start], 1)
            self.run(self.agent.on_planner(call.token, outcome, "", self.now))
        return n

    def request(self, requester: str, i: int, attempt: int = 0) -> None:
        self.run(self.agent.on_request(RequestIn(
            f"{requester}-n-{i}", requester, attempt, "help", "c1", "a pallet", X_C, 0,
            ("lift pallets",), "can navigate; cannot lift pallets"), self.now))

    def answers(self, request_id: str) -> list[dict]:
        return [p.fields for p in self.published if p.kind == "offer"
                and p.fields["request_id"] == request_id]

    def of(self, kind: str, **match) -> list[dict]:
        return [e for e in self.events if e["event"] == kind
                and all(e.get(k) == v for k, v in match.items())]


def test_a_flood_is_rate_limited_and_each_requester_is_priced_once_at_a_time():
    h = Helper(IntakeConfig(rate=1.0, burst=4, max_pricing=4))
    for i in range(300):
        h.request("mobile_9", i)
    # the bucket let 4 in, the rest is dropped; of the 4, one is priced, one waits, two were
    # superseded (declined, so the requester hears of it)
    assert len(h.calls) == 1
    assert h.agent.intake_drops.total == 296 + 3
    dropped = h.of("request_dropped", requester_id="mobile_9")
    assert {e["reason"] for e in dropped} == {"rate limit", "superseded"}
    assert len(dropped) == 2                       # once per requester and reason a minute
    # a genuine requester is priced while the flood's pricing is in flight
    h.request("mobile_1", 0)
    assert len(h.calls) == 2
    assert h.answer_all() == 3                     # mobile_9's newest started once its old call
    offer = h.answers("mobile_1-n-0")              # returned; its old result was discarded
    assert len(offer) == 1 and offer[0]["can_help"]
    assert [o["can_help"] for o in h.answers("mobile_9-n-0")] == [False]
    assert "superseded" in h.answers("mobile_9-n-0")[0]["decline_reason"]
    assert [o["can_help"] for o in h.answers("mobile_9-n-3")] == [True]
    assert not h.agent._pricing                    # noqa: SLF001 - nothing left in flight
    # the bucket refills with time: one more request per second
    h.now += 1.0
    h.request("mobile_9", 1000)
    h.request("mobile_9", 1001)
    assert len(h.calls) == 1
    h.now += 61.0                                  # a minute later the drops are reported again
    for i in range(2000, 2010):
        h.request("mobile_9", i)
    assert len(h.of("request_dropped", requester_id="mobile_9", reason="rate limit")) == 2


def test_a_newer_attempt_supersedes_the_one_being_priced():
    h = Helper()
    h.request("mobile_1", 0, attempt=0)
    h.request("mobile_1", 0, attempt=1)
    h.request("mobile_1", 0, attempt=1)            # a DDS duplicate of the newer attempt
    assert h.of("ignored", what="duplicate request", attempt=1)
    assert len(h.calls) == 1
    h.answer_all()
    offers = h.answers("mobile_1-n-0")
    assert [(o["attempt"], o["can_help"]) for o in offers] == [(0, False), (1, True)]


def test_beyond_max_pricing_requests_are_declined_busy():
    h = Helper(IntakeConfig(rate=5.0, burst=5, max_pricing=2))
    for requester in ("mobile_1", "mobile_2", "mobile_9"):
        h.request(requester, 0)
    assert len(h.calls) == 2
    busy = h.answers("mobile_9-n-0")
    assert len(busy) == 1 and not busy[0]["can_help"]
    assert busy[0]["decline_reason"].startswith("busy")
    assert h.of("request_dropped", reason="busy", requester_id="mobile_9")
    h.answer_all()
    h.request("mobile_9", 1)                       # room again
    assert len(h.calls) == 1


def test_a_failed_reasoning_declines_and_frees_the_requester():
    h = Helper()
    effects = h.agent.on_request(RequestIn("mobile_1-n-0", "mobile_1", 0, "help", "c1", "p",
                                           X_C, 0, ("lift pallets",), ""), h.now)
    think = next(e for e in effects if isinstance(e, Think))
    h.run(h.agent.on_thought(think.token, None, "RuntimeError: boom", h.now))
    assert [o["can_help"] for o in h.answers("mobile_1-n-0")] == [False]
    assert "reasoning failed" in h.answers("mobile_1-n-0")[0]["decline_reason"]
    h.request("mobile_1", 1)
    assert len(h.calls) == 1                       # the requester is not stuck


def test_a_reset_forgets_the_pricings():
    h = Helper()
    h.request("mobile_1", 0)
    h.request("mobile_1", 1)
    h.run(h.agent.reset("test", h.now, "m"))
    h.calls = [c for c in h.calls if not c.help_spec]
    assert not h.agent._pricing and not h.agent._job_of   # noqa: SLF001
    h.request("mobile_1", 2)
    assert sum(1 for c in h.calls if c.help_spec) == 1


@pytest.mark.parametrize("bad", [dict(rate=0.0), dict(burst=0), dict(max_pricing=0)])
def test_intake_config_is_checked(bad):
    with pytest.raises(ValueError):
        IntakeConfig(**bad)
