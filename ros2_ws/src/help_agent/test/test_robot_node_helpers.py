"""The plain helpers the robot node is wired from: parameter rules, events lines and message
conversions (help_msgs types, no rclpy, no DDS)."""

from __future__ import annotations

import json

import pytest

from help_agent import events, robot_config
from help_agent import robot_messages as convert
from help_agent.parameters import PARAMETERS, TEST_FAULTS_ARG, TEST_FAULTS_ENV
from help_agent.robot_agent import CallPlanner, Faults
from help_common import auth, names
from help_msgs.msg import Conflict, HelpAck, HelpOffer, HelpRequest, RobotState
from help_msgs.srv import PlanPath


def _values(**changes):
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(changes)
    return robot_config.normalized(values)


def test_normalized_turns_ros_values_into_plain_lists():
    values = robot_config.normalized({"tasks": None, "start_cell": (1, 2)})
    assert values == {"tasks": [], "start_cell": [1, 2]}
    assert robot_config.normalized({"tasks": ("F a", 3), "start_cell": [0, 0]})["tasks"] == \
        ["F a", "3"]


def test_test_faults_need_the_flag_or_the_environment():
    enabled = robot_config.test_faults_enabled
    assert not enabled(["robot_node"], {})
    assert enabled(["robot_node", TEST_FAULTS_ARG], {})
    assert enabled(["robot_node"], {TEST_FAULTS_ENV: "1"})
    assert not enabled(["robot_node"], {TEST_FAULTS_ENV: "yes"})


def test_startup_checks_id_namespace_and_faults():
    assert robot_config.startup(_values(), "/forklift_1", test_faults=False) == \
        ("forklift_1", Faults())
    with pytest.raises(SystemExit, match="disagree"):
        robot_config.startup(_values(robot_id="mobile_1"), "/forklift_1", test_faults=False)
    with pytest.raises(SystemExit, match="bad parameters: strategy"):
        robot_config.startup(_values(strategy="best"), "/forklift_1", test_faults=False)
    faulty = _values(test_offer_delay=1.0)
    with pytest.raises(SystemExit, match="test fault parameters need"):
        robot_config.startup(faulty, "/forklift_1", test_faults=False)
    assert robot_config.startup(faulty, "/forklift_1", test_faults=True)[1].offer_delay == 1.0


def test_check_change_refuses_read_only_and_bad_values():
    current = _values()
    assert robot_config.check_change(current, [("bidding_window", 2.0)], enforcing=False) == ""
    assert robot_config.check_change(current, [("event_log", "/tmp/x")], enforcing=False) == \
        "event_log is read-only after start"
    assert robot_config.check_change(current, [("event_log", "")], enforcing=False) == ""
    assert "not a file under the allowed folders" in robot_config.check_change(
        current, [("model_path", "/m.gguf")], enforcing=False)
    assert robot_config.check_change(current, [("model_path", "/m.gguf")], enforcing=True) == \
        "model_path is read-only in auth mode enforce: use the signed ~/control service"
    assert robot_config.check_change(current, [("horizon", 0)], enforcing=False) == \
        "horizon must be >= 1"
    assert robot_config.check_change(current, [("tasks", None)], enforcing=False) == ""
    assert robot_config.check_change(current, [("start_cell", "x")], enforcing=False).startswith(
        "start_cell must be")
    assert robot_config.check_change(current, [("horizon", "x")], enforcing=False) == \
        "horizon must be an integer, got 'x'"


def test_unavailable_backend_falls_back_to_the_template():
    reasoner, error = robot_config.reasoner(_values(llm_backend="no-such-backend"), "f1",
                                            log=lambda record: None)
    assert getattr(reasoner, "backend", "") == "template" and error


def test_event_line_levels_and_the_short_llm_line(tmp_path):
    line, warning, text = events.event_line("f1", "offer", {"request_id": "r"}, 12.345678)
    assert json.loads(line) == {"t": 12.3457, "robot": "f1", "event": "offer", "request_id": "r"}
    assert (warning, text) == (False, line)
    assert events.event_line("f1", "dropped", {}, 0.0)[1] is True
    line, warning, text = events.event_line("f1", "llm", {"prompt": "long", "grammar": "g",
                                                        "answer": "a"}, 0.0)
    assert not warning and "prompt" in json.loads(line) and json.loads(text) == {
        "t": 0.0, "robot": "f1", "event": "llm", "answer": "a"}
    path = tmp_path / "events.jsonl"
    assert events.append(str(path), "one") == "" and events.append(str(path), "two") == ""
    assert path.read_text() == "one\ntwo\n"
    assert events.append("", "ignored") == ""
    assert events.append(str(tmp_path / "no" / "dir"), "x").startswith("cannot write event_log")


def test_fill_converts_cells_plans_and_regions():
    msg = convert.fill(HelpOffer(), {"helper_cell": (3, 4), "plan": [(3, 4), (3, 5)],
                                     "help_regions": {"drop": [(1, 1)]}, "tau_help": 2})
    assert (msg.helper_cell.x, msg.helper_cell.y) == (3, 4)
    assert [(c.x, c.y) for c in msg.plan] == [(3, 4), (3, 5)]
    assert [(r.name, [(c.x, c.y) for c in r.cells]) for r in msg.help_regions] == \
        [("drop", [(1, 1)])]
    assert msg.tau_help == 2


def test_inbox_kinds_and_incoming_conversions():
    assert convert.INBOX["ack"] == (HelpAck, names.ACKS)
    request = convert.fill(HelpRequest(), {"request_id": "r-1", "requester_id": "m1",
                                           "attempt": 1, "conflict_cell": (7, 4),
                                           "required_capabilities": ["lift"]})
    event = convert.request_in(request)
    assert (event.request_id, event.attempt, event.conflict_cell) == ("r-1", 1, (7, 4))
    assert event.required_capabilities == ("lift",)


def test_claims_of_conflicts_and_peer_states():
    conflict = convert.claim(Conflict, names.CONFLICTS, "f1")
    assert conflict(Conflict()) == (auth.detector_id("f1"), auth.OPERATOR_ID)
    state = convert.claim(RobotState, "/m1/state", "f1")
    assert state(RobotState()) == "m1"
    assert convert.claim(HelpOffer, names.OFFERS, "f1") is None
    assert convert.claim(RobotState, names.STATE, "f1") is None        # own relative topic


def test_plan_request_and_outcome():
    effect = CallPlanner(4, (1, 2), "F a", "F b", {"site": [(2, 2)]}, "offer", 5.0)
    request = convert.plan_request(effect, "yaml", {"horizon": 40, "encoding": "auto",
                                                    "plan_time_limit": 20.0})
    assert (request.start.x, request.start.y, request.spec, request.help_spec) == \
        (1, 2, "F a", "F b")
    assert (request.map_yaml, request.horizon, request.time_limit) == ("yaml", 40, 20.0)
    assert [r.name for r in request.extra_regions] == ["site"]
    response = PlanPath.Response(status="optimal", message="", makespan=3, tau_help=2,
                                 tau_new=1, orig_makespan=2, solve_seconds=0.5)
    response.path = convert.fill(RobotState(), {"plan": [(1, 2), (1, 3)]}).plan
    outcome = convert.plan_outcome(response)
    assert outcome.path == [(1, 2), (1, 3)] and outcome.tau_help == 2
    assert (outcome.makespan, outcome.orig_makespan, outcome.solve_seconds) == (3, 2, 0.5)
