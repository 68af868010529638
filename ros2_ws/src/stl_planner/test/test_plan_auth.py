"""Signed PlanPath calls (issue #27), both ends as plain code: the planner's check of a request
(``stl_planner.plan_auth``) and the robot's check of an answer
(``help_agent.planner_calls.check_answer``)."""

from __future__ import annotations

import pytest

pytest.importorskip("cryptography")

from help_agent.planner_calls import NOT_AUTHENTIC, answer_problem, check_answer  # noqa: E402
from help_common import auth  # noqa: E402
from help_msgs.srv import PlanPath  # noqa: E402
from stl_planner.plan_auth import (  # noqa: E402
    RefusalLog,
    authenticate,
    bind_response,
    response_topic,
)

SERVICE = "/planner/plan_path"


@pytest.fixture
def keys():
    signers = {name: auth.Signer(name, auth.generate_key())
               for name in ("r1", "r2", auth.PLANNER_ID)}
    registry = auth.registry_of(signers.values())
    return signers, registry


def _verifier(registry) -> auth.Verifier:
    return auth.Verifier(registry)


def _request(client: str, signer: auth.Signer | None, topic: str = SERVICE):
    req = PlanPath.Request(client_id=client, spec="F(dock_west)", horizon=20)
    if signer is not None:
        signer.sign(req, topic)
    return req


def test_planner_accepts_a_request_signed_by_its_client(keys):
    signers, registry = keys
    check = authenticate(_request("r1", signers["r1"]), SERVICE, "enforce", _verifier(registry))
    assert check.refuse == "" and check.verdict is None and check.client == "r1"


@pytest.mark.parametrize("client, signer, topic, reason", [
    ("r1", None, SERVICE, "unsigned"),
    ("r1", "r2", SERVICE, "wrong_signer"),            # r2 asking in r1's name
    ("", "r1", SERVICE, "wrong_signer"),              # no client named
    ("r1", "r1", "/other/plan_path", "bad_signature"),   # signed for another service
    ("mallory", "r1", SERVICE, "wrong_signer"),
])
def test_planner_refuses_requests_not_signed_by_their_client(keys, client, signer, topic,
                                                             reason):
    signers, registry = keys
    req = _request(client, signers[signer] if signer else None, topic)
    check = authenticate(req, SERVICE, "enforce", _verifier(registry))
    assert check.refuse.startswith(f"request not authentic: {reason}"), check
    assert check.verdict is not None and check.verdict.reason == reason
    # warn: the same finding, reported, but served
    warn = authenticate(req, SERVICE, "warn", _verifier(registry))
    assert warn.refuse == "" and warn.verdict is not None and warn.verdict.reason == reason
    # off: nothing checked
    assert authenticate(req, SERVICE, "off", None) == type(check)(client)


def test_planner_refuses_a_replayed_request(keys):
    signers, registry = keys
    verifier = _verifier(registry)
    req = _request("r1", signers["r1"])
    assert authenticate(req, SERVICE, "enforce", verifier).refuse == ""
    again = authenticate(req, SERVICE, "enforce", verifier)
    assert again.refuse.startswith("request not authentic: replay")


def test_a_malformed_request_is_refused_not_raised(keys):
    _, registry = keys

    class Broken:
        client_id = "r1"
        auth = None

    check = authenticate(Broken(), SERVICE, "enforce", _verifier(registry))
    assert check.refuse.startswith("request not authentic: malformed")


def _answer(req, signer: auth.Signer | None, topic: str | None = None):
    resp = PlanPath.Response(status="optimal", makespan=0)
    if topic is None:
        return bind_response(resp, req, signer, SERVICE)
    bind_response(resp, req, None, SERVICE)
    signer.sign(resp, topic)
    return resp


def test_the_robot_accepts_the_planners_answer_to_its_request(keys):
    signers, registry = keys
    req = _request("r1", signers["r1"])
    resp = _answer(req, signers[auth.PLANNER_ID])
    assert (resp.client_id, resp.request_counter) == ("r1", req.auth.counter)
    assert resp.request_epoch == getattr(req.auth, "epoch", 0)
    assert resp.auth.signer_id == auth.PLANNER_ID
    assert check_answer(resp, req, SERVICE, "r1", _verifier(registry)).ok


def test_the_robot_refuses_answers_that_are_not_the_planners_to_its_request(keys):
    signers, registry = keys
    verifier = _verifier(registry)
    req = _request("r1", signers["r1"])
    other = _request("r1", signers["r1"])           # a later request of the same robot
    cases = {
        "unsigned": _answer(req, None),
        "wrong_signer": _answer(req, signers["r2"]),     # an impostor holding a robot key
        "bad_signature": _answer(req, signers[auth.PLANNER_ID], topic=SERVICE),  # a request's
        "not_this_request": _answer(other, signers[auth.PLANNER_ID]),  # replayed answer
    }
    for reason, resp in cases.items():
        verdict = check_answer(resp, req, SERVICE, "r1", verifier)
        assert not verdict.ok and verdict.reason == reason, (reason, verdict)
        assert answer_problem(verdict).startswith(f"{NOT_AUTHENTIC}: {reason}")
    # the planner's answer to r2's request does not serve r1
    r2_req = _request("r2", signers["r2"])
    verdict = check_answer(_answer(r2_req, signers[auth.PLANNER_ID]), req, SERVICE, "r1",
                           verifier)
    assert not verdict.ok and verdict.reason == "not_this_request"
    assert "client_id 'r2'" in verdict.detail
    # an answer changed on the way (a plan swapped in) does not verify
    genuine = _answer(req, signers[auth.PLANNER_ID])
    genuine.makespan = 1
    assert check_answer(genuine, req, SERVICE, "r1", verifier).reason == "bad_signature"
    assert response_topic(SERVICE) == SERVICE + "/response"


def test_refusal_log_is_rate_limited_per_client():
    log = RefusalLog(every_s=10.0, max_keys=2)
    assert log.due("a", "map", 0.0) == 1
    assert [log.due("a", "map", t) for t in (1.0, 2.0, 3.0)] == [0, 0, 0]
    assert log.due("b", "map", 3.0) == 1
    assert log.due("a", "map", 10.5) == 4          # this one and the three held back
    for i in range(10):                              # forged client ids: bounded memory
        log.due(f"x{i}", "map", 11.0)
    assert len(log._last) <= 2                       # noqa: SLF001
