"""The planner node under a red team's requests (issue #27), as a real process over DDS in auth
mode enforce: an alias-bomb map sent together with a genuine request, requests not signed by
their client, and every answer signed by the planner and bound to its request."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("cryptography")

from help_agent.planner_calls import check_answer  # noqa: E402
from help_common import auth, names  # noqa: E402
from help_common.keystore import Keystore, fleet_key_ids  # noqa: E402
from help_msgs.msg import GridCell  # noqa: E402
from help_msgs.srv import PlanPath  # noqa: E402
from warehouse_testing import ProcessGroup, TestNode, predicate, services, wait_for  # noqa: E402

pytestmark = pytest.mark.multiprocess

CONFIG = Path(__file__).resolve().parents[1] / "config" / "planner.yaml"
SERVICE = names.PLANNER_SERVICE


def alias_bomb(levels: int = 8) -> str:
    lines = ['a0: &a0 ["lol"]']
    for n in range(1, levels + 1):
        lines.append(f"a{n}: &a{n} [" + ",".join([f"*a{n - 1}"] * 9) + "]")
    return "\n".join([*lines, f"name: *a{levels}", 'grid: ["..."]'])


def _request(client: str, signer: auth.Signer | None, map_yaml: str = "") -> PlanPath.Request:
    req = PlanPath.Request(client_id=client, map_yaml=map_yaml, spec="F(dock_west)",
                           horizon=30, time_limit=10.0, start=GridCell(x=13, y=4))
    if signer is not None:
        signer.sign(req, SERVICE)
    return req


@pytest.fixture(scope="module")
def secure_planner(ros_env, ros_domain, tmp_path_factory):
    store = Keystore.create(tmp_path_factory.mktemp("keys") / "keys", fleet_key_ids(["r1", "r2"]))
    env = dict(ros_env, HELP_AUTH_MODE="enforce", HELP_KEYSTORE=str(store.root))
    group = ProcessGroup(tmp_path_factory.mktemp("planner"), env)
    proc = group.start("planner", [
        sys.executable, "-m", "stl_planner.planner_node", "--ros-args", "--params-file",
        str(CONFIG), "-r", f"__ns:=/{names.PLANNER_NAMESPACE}", "-p", "max_workers:=2"])
    node = TestNode(ros_domain, "planner_hardening_test")
    client = node.node.create_client(PlanPath, SERVICE)
    try:
        wait_for(node, services(SERVICE), timeout=90, processes=[proc])
        wait_for(node, predicate("the planner matched", client.service_is_ready,
                                 seen=proc.log_tail), timeout=60, processes=[proc])
        yield proc, node, client, store
    finally:
        node.close()
        group.stop()
    group.assert_healthy()


def _call_all(node, proc, client, requests: dict[str, PlanPath.Request]) -> dict:
    futures = {name: client.call_async(req) for name, req in requests.items()}
    wait_for(node, predicate("every answer", lambda: all(f.done() for f in futures.values()),
                             seen=lambda: f"{ {n: f.done() for n, f in futures.items()} }; "
                                          f"planner: {proc.log_tail()}"),
             timeout=120, processes=[proc])
    return {name: f.result() for name, f in futures.items()}


def test_a_map_bomb_is_refused_and_a_genuine_request_sent_with_it_is_answered(secure_planner):
    proc, node, client, store = secure_planner
    r1, r2 = store.load_signer("r1"), store.load_signer("r2")
    verifier = store.verifier()
    requests = {"bomb": _request("r2", r2, alias_bomb()),
                "deeper": _request("r2", r2, alias_bomb(20)),
                "genuine": _request("r1", r1)}
    answers = _call_all(node, proc, client, requests)
    for name in ("bomb", "deeper"):
        assert answers[name].status == "error"
        assert answers[name].message.startswith("request refused: map_yaml: map YAML defines "
                                                "an anchor"), answers[name].message
        assert "anchors and aliases are not allowed" in answers[name].message
    genuine = answers["genuine"]
    assert genuine.status == "optimal", genuine.message
    assert (genuine.path[0].x, genuine.path[0].y) == (13, 4)
    # every answer is the planner's, bound to its request
    for name, resp in answers.items():
        assert check_answer(resp, requests[name], SERVICE, requests[name].client_id,
                            verifier).ok, name
    assert proc.popen.poll() is None
    assert "Traceback" not in proc.log_text()


def test_requests_not_signed_by_their_client_are_refused(secure_planner):
    proc, node, client, store = secure_planner
    r1, r2 = store.load_signer("r1"), store.load_signer("r2")
    genuine = _request("r1", r1)
    requests = {"unsigned": _request("r1", None),
                "in_r1s_name": _request("r1", r2),
                "no_client": _request("", r1),
                "genuine": genuine}
    answers = _call_all(node, proc, client, requests)
    assert answers["unsigned"].message == "request not authentic: unsigned"
    assert answers["in_r1s_name"].message.startswith("request not authentic: wrong_signer")
    assert answers["no_client"].message.startswith("request not authentic: wrong_signer")
    assert all(answers[n].status == "error" and not answers[n].path
               for n in ("unsigned", "in_r1s_name", "no_client"))
    assert answers["genuine"].status == "optimal", answers["genuine"].message
    # a replayed genuine request is refused too
    (replayed,) = _call_all(node, proc, client, {"again": genuine}).values()
    assert replayed.message.startswith("request not authentic: replay"), replayed.message
    # refusals are logged, rate-limited per signer (r1's replay after its request without a
    # client id is only counted), never a traceback
    wait_for(node, predicate("the refusals in the planner's log",
                             lambda: "request(s) from 'r1' refused" in proc.log_text(),
                             seen=proc.log_tail), timeout=30, processes=[proc])
    log = proc.log_text()
    assert log.count("signed by r1: ") == 1 and "signed by r2: wrong_signer" in log
    assert "signed by nobody: unsigned" in log
    assert "Traceback" not in proc.log_text()
