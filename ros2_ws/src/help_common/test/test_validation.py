"""Boundary checks: every malformed field of every incoming message type is caught."""

from __future__ import annotations

import math

import pytest

msg = pytest.importorskip("help_msgs.msg")

from help_common import validation as v  # noqa: E402

BOUNDS = v.Bounds(width=15, height=10, max_cost=40)


def _request(**kw):
    m = msg.HelpRequest(request_id="mobile_1-123-0", requester_id="mobile_1", attempt=0,
                        description="help", conflict_cell=msg.GridCell(x=7, y=4),
                        required_capabilities=["lift pallets"], bidding_window=3.0)
    for k, val in kw.items():
        setattr(m, k, val)
    return m


def _offer(**kw):
    m = msg.HelpOffer(request_id="mobile_1-123-0", helper_id="forklift_1", can_help=True,
                      helper_cell=msg.GridCell(x=7, y=9), tau_help=10, tau_new=7,
                      plan=[msg.GridCell(x=7, y=9)], plan_status=1)
    for k, val in kw.items():
        setattr(m, k, val)
    return m


def _conf(**kw):
    m = msg.HelpConfirmation(request_id="mobile_1-123-0", requester_id="mobile_1",
                             helper_id="forklift_1", decision=1, sequence=0)
    for k, val in kw.items():
        setattr(m, k, val)
    return m


def _ack(**kw):
    m = msg.HelpAck(request_id="mobile_1-123-0", requester_id="mobile_1",
                    helper_id="forklift_1", result=1, sequence=0)
    for k, val in kw.items():
        setattr(m, k, val)
    return m


def test_good_messages_pass():
    assert v.check_request(_request(), BOUNDS) == ""
    assert v.check_offer(_offer(), BOUNDS) == ""
    assert v.check_confirmation(_conf()) == ""
    assert v.check_ack(_ack()) == ""
    assert v.check_conflict(msg.Conflict(cell=msg.GridCell(x=1, y=1), confidence=1.0),
                            BOUNDS) == ""


@pytest.mark.parametrize(("field", "value", "words"), [
    ("requester_id", "x/y", "not a valid id"),
    ("requester_id", "", "not a valid id"),
    ("requester_id", "a" * 65, "not a valid id"),
    ("request_id", "", "non-empty"),
    ("request_id", "a b", "characters"),
    ("request_id", "r" * 200, "non-empty"),
    ("conflict_cell", msg.GridCell(x=15, y=0), "off the 15x10 map"),
    ("conflict_cell", msg.GridCell(x=-1, y=0), "off the"),
    ("description", "x" * 5000, "chars"),
    ("bidding_window", math.nan, "not finite"),
    ("bidding_window", -1.0, "outside"),
    ("required_capabilities", ["lift"] * 100, "entries"),
])
def test_bad_requests_are_caught(field, value, words):
    assert words in v.check_request(_request(**{field: value}), BOUNDS)


@pytest.mark.parametrize(("field", "value", "words"), [
    ("helper_id", "x/y", "not a valid id"),
    ("tau_help", -5, "outside"),
    ("tau_new", 41, "outside"),
    ("solve_seconds", math.inf, "not finite"),
    ("plan_status", 9, "not one of"),
    ("plan", [msg.GridCell(x=99, y=0)], "off the"),
    ("help_stl", "F(a)" * 1000, "chars"),
])
def test_bad_offers_are_caught(field, value, words):
    assert words in v.check_offer(_offer(**{field: value}), BOUNDS)


def test_a_decline_may_carry_any_bounded_price():
    assert v.check_offer(_offer(can_help=False, tau_help=-1, tau_new=-1), BOUNDS) == ""


@pytest.mark.parametrize(("field", "value", "words"), [
    ("decision", 0, "not one of"), ("decision", 7, "not one of"),
    ("helper_id", "", "not a valid id"), ("requester_id", "a__b", "not a valid id"),
    ("sequence", 2**32 - 1, "outside"),
])
def test_bad_confirmations_are_caught(field, value, words):
    assert words in v.check_confirmation(_conf(**{field: value}))


@pytest.mark.parametrize(("field", "value", "words"), [
    ("result", 0, "not one of"), ("result", 6, "not one of"), ("helper_id", "9x", "valid id"),
])
def test_bad_acks_are_caught(field, value, words):
    assert words in v.check_ack(_ack(**{field: value}))


def test_world_state_with_a_bad_robot_is_caught():
    robot = msg.RobotState(robot_id="forklift_1", cell=msg.GridCell(x=3, y=3), status="flying")
    assert "status" in v.check_world_state(msg.WorldState(robots=[robot]), BOUNDS)
    robot.status = "idle"
    assert v.check_world_state(msg.WorldState(robots=[robot]), BOUNDS) == ""
    robot.cell = msg.GridCell(x=30, y=3)
    assert "off the" in v.check_world_state(msg.WorldState(robots=[robot]), BOUNDS)


def test_sender_of_never_echoes_an_invalid_id():
    assert v.sender_of(_offer()) == "forklift_1"
    assert v.sender_of(_offer(helper_id="../../etc")) == "<invalid id>"


def test_drop_log_logs_once_per_sender_and_minute_and_stays_bounded():
    log = v.DropLog(period=60.0, max_keys=4, max_lines=3)
    assert log.drop("offers", "a", 0.0) == 1
    assert log.drop("offers", "a", 1.0) is None
    assert log.drop("offers", "a", 2.0) is None
    assert log.drop("offers", "a", 61.0) == 3          # the two suppressed ones are reported
    assert log.drop("offers", "a", 61.0, kind="tau_help") == 1      # another problem
    assert log.drop("offers", "b", 61.5) == 1
    assert log.drop("offers", "c", 62.0) is None        # the global line budget is spent
    assert log.drop("offers", "d", 62.0) is None
    for i in range(100):
        log.drop("offers", f"s{i}", 63.0)
    assert len(log._last) <= 4                           # noqa: SLF001
    assert log.total == 108 and log.by_topic["offers"] == 108
