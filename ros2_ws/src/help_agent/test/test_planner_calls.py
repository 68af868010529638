"""Planner-call bookkeeping of the robot node on a fake clock (no ROS, no planner)."""

from __future__ import annotations

import math

from help_agent.planner_calls import Finished, PendingCall, PlannerCalls
from help_agent.robot_agent import PlanOutcome

SERVICE = "/planner/plan_path"
OPTIMAL = PlanOutcome("optimal", "ok", [(1, 1), (1, 2)], makespan=1, solve_seconds=0.25)


def _sent_call(calls: PlannerCalls, token: int = 1, *, now: float = 10.0) -> int:
    calls.add(token, f"request-{token}", what="offer", wait=5.0, now=now)
    step = calls.check(token, now, ready=True)
    assert isinstance(step, PendingCall) and step.request == f"request-{token}"
    return calls.sent(token, f"future-{token}", now)


def test_unsent_call_gives_up_exactly_at_its_wait():
    calls = PlannerCalls(SERVICE, timeout=30.0)
    calls.add(7, "req", what="offer", wait=5.0, now=100.0)
    assert calls.due(104.999, ready=False) == []
    assert calls.check(7, 104.999, ready=False) is None and 7 in calls
    assert calls.due(105.0, ready=False) == [7]
    done = calls.check(7, 105.0, ready=False)
    assert isinstance(done, Finished)
    assert done.token == 7 and done.outcome is None and done.handle is None
    assert done.error == f"planner service {SERVICE} is not available"
    assert done.seconds == 5.0
    assert 7 not in calls and len(calls) == 0
    assert calls.check(7, 200.0, ready=False) is None          # reported once only


def test_own_task_call_waits_for_the_service_for_ever():
    calls = PlannerCalls(SERVICE, timeout=30.0)
    calls.add(1, "req", what="own tasks", wait=math.inf, now=0.0)
    assert calls.due(1e9, ready=False) == []
    assert calls.due(1e9, ready=True) == [1]                   # the service appeared: send


def test_sent_call_times_out_exactly_at_its_deadline_and_a_late_answer_is_ignored():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    epoch = _sent_call(calls, now=10.0)
    assert calls.due(11.999, ready=True) == []                 # sent: not started twice
    assert calls.check(1, 11.999, ready=True) is None
    assert calls.due(12.0, ready=True) == [1]
    done = calls.check(1, 12.0, ready=True)
    assert isinstance(done, Finished)
    assert done.error == "planner did not answer within 2.0 s"
    assert done.handle == "future-1"                           # to withdraw from the client
    assert done.event() == {"what": "offer", "status": "none",
                            "error": "planner did not answer within 2.0 s", "seconds": 2.0,
                            "solve_seconds": None}
    assert calls.answered(1, epoch, OPTIMAL, "", 12.5) is None  # late: already reported


def test_answer_before_the_deadline_ends_the_call():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    epoch = _sent_call(calls, now=10.0)
    done = calls.answered(1, epoch, OPTIMAL, "", 11.5)
    assert done is not None and done.outcome is OPTIMAL and done.handle is None
    assert done.event() == {"what": "offer", "status": "optimal", "error": "ok",
                            "seconds": 1.5, "solve_seconds": 0.25}
    assert calls.due(100.0, ready=True) == []                  # no timeout afterwards
    assert calls.answered(1, epoch, OPTIMAL, "", 11.6) is None  # a duplicate answer


def test_failed_call_reports_its_error():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    epoch = _sent_call(calls)
    done = calls.answered(1, epoch, None, "planner call failed: boom", 10.1)
    assert done.event()["status"] == "none"
    assert done.event()["error"] == "planner call failed: boom"


def test_the_timeout_is_the_one_the_call_was_sent_with():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    _sent_call(calls, 1, now=0.0)
    calls.timeout = 5.0                                        # a parameter change
    _sent_call(calls, 2, now=0.0)
    assert calls.due(2.0, ready=True) == [1]
    assert "within 2.0 s" in calls.check(1, 2.0, ready=True).error
    assert calls.due(4.9, ready=True) == []
    assert "within 5.0 s" in calls.check(2, 5.0, ready=True).error


def test_forget_drops_every_call_and_makes_old_answers_stale():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    epoch = _sent_call(calls, 1)
    calls.add(2, "unsent", what="offer", wait=5.0, now=10.0)
    assert calls.forget() == ["future-1"]                      # only sent ones to withdraw
    assert len(calls) == 0 and calls.due(1e9, ready=True) == []
    assert calls.answered(1, epoch, OPTIMAL, "", 10.5) is None
    # a new call after the reset answers under the new epoch; an old-epoch answer for the
    # same token is still ignored
    new_epoch = _sent_call(calls, 1, now=11.0)
    assert new_epoch == epoch + 1
    assert calls.answered(1, epoch, OPTIMAL, "", 11.5) is None and 1 in calls
    assert calls.answered(1, new_epoch, OPTIMAL, "", 11.5) is not None


def test_due_lists_oldest_first_and_check_skips_calls_gone_meanwhile():
    calls = PlannerCalls(SERVICE, timeout=2.0)
    for token in (3, 1, 2):
        calls.add(token, "req", what="offer", wait=1.0, now=0.0)
    assert calls.due(1.0, ready=False) == [3, 1, 2]
    calls.forget()                     # e.g. the first outcome reset the robot
    assert [calls.check(t, 1.0, ready=False) for t in (3, 1, 2)] == [None, None, None]
