"""llm_node over DDS with the real GGUF: two robots' requests interleaved, prefix reuse visible.

One llm_node process (own ROS_DOMAIN_ID) and two clients (``ServiceLanguageModel``, each with
its own rclpy context, as a robot's reasoning thread uses it). The two robots alternate between
two prompt kinds, so every prefix is evicted from the live KV state by the other kind before it
is used again: the saved prefix states must make the later calls evaluate only their suffix.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("rclpy")

from help_agent import reasoning  # noqa: E402
from help_agent.llm import LanguageModelError, ServiceLanguageModel  # noqa: E402

pytestmark = pytest.mark.multiprocess


def _domain(offset: int) -> int:
    return 1 + (os.getpid() + offset) % 100


def test_client_without_a_service_fails_fast_and_readably():
    client = ServiceLanguageModel("forklift_9", service="/nobody/generate", timeout=1.0,
                                  connect_timeout=0.5, domain_id=_domain(71))
    try:
        start = time.monotonic()
        with pytest.raises(LanguageModelError, match="not available"):
            client.generate("hello")
        assert time.monotonic() - start < 5.0
    finally:
        client.close()
    with pytest.raises(LanguageModelError, match="closed"):
        client.generate("hello")


@pytest.fixture(scope="module")
def llm_node(tmp_path_factory):
    pytest.importorskip("llama_cpp")
    from help_agent import llm

    try:
        llm.default_model_path()
    except llm.LanguageModelError as exc:
        pytest.skip(str(exc))
    domain = _domain(29)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = tmp_path_factory.mktemp("llm_node") / "llm_node.log"
    proc = subprocess.Popen([sys.executable, "-m", "help_agent.llm_node", "--ros-args",
                             "-r", "__ns:=/llm", "-p", "diagnostics_period:=0.5"],
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    try:
        yield domain, proc, log
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.mark.llm
def test_two_robots_interleaved_are_both_answered_with_prefix_reuse(llm_node):
    domain, proc, log = llm_node
    # two robots of different kinds, each with its own conflict: no two prompts are the same,
    # so every call is really served by the model (identical ones are the memo's, checked last)
    me = {"forklift_1": reasoning.RobotProfile("forklift_1", "forklift",
                                               "can navigate; can lift pallets", (2, 9)),
          "mobile_2": reasoning.RobotProfile("mobile_2", "mobile_picker",
                                             "can navigate; cannot lift pallets", (14, 1))}
    conflicts = {"forklift_1": reasoning.ConflictInfo("c1", "a pallet blocks the aisle",
                                                      "pallet", (7, 4)),
                 "mobile_2": reasoning.ConflictInfo("c2", "a box stands in the cross aisle",
                                                    "box", (10, 5))}
    picker = reasoning.RobotProfile("mobile_1", "mobile_picker",
                                    "can navigate; cannot lift pallets", (7, 3))
    requests = {"can": reasoning.RequestInfo("r1", "mobile_1", "", "a pallet blocks the aisle",
                                             (7, 4), ("lift pallets",)),
                "can_other": reasoning.RequestInfo("r2", "mobile_3", "", "a pallet in the aisle",
                                                   (12, 2), ("lift pallets",))}
    clients = {rid: ServiceLanguageModel(rid, timeout=240.0, connect_timeout=120.0,
                                         domain_id=domain) for rid in me}
    for client in clients.values():
        client.register_prefix(reasoning.can_help_prefix())
        client.register_prefix(reasoning.need_help_prefix())
    results: dict[str, list] = {rid: [] for rid in me}
    errors: list[BaseException] = []

    def robot(rid: str) -> None:
        try:
            for kind in ("can", "need", "can_other", "can"):
                if kind != "need":
                    prompt = reasoning.can_help_prompt(requests[kind], me[rid])
                    grammar = reasoning.can_help_grammar()
                else:
                    prompt = reasoning.need_help_prompt(conflicts[rid], picker)
                    grammar = reasoning.need_help_grammar(conflicts[rid].cell)
                # a few tokens suffice: the test is about queueing and prefix reuse
                out = clients[rid].generate(prompt, grammar=grammar, max_tokens=4,
                                            stop=("\n\n",), seed=0)
                results[rid].append((kind, out))
        except BaseException as exc:  # noqa: BLE001 - reported by the test thread
            errors.append(exc)

    threads = [threading.Thread(target=robot, args=(rid,)) for rid in me]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(600)
        assert not any(t.is_alive() for t in threads), "a client never got its answers"
        assert not errors, errors
        assert proc.poll() is None, log.read_text()[-2000:]
        for rid, outs in results.items():
            assert [k for k, _ in outs] == ["can", "need", "can_other", "can"], rid
            first, repeat = outs[0][1], outs[3][1]
            assert first.prompt_eval_tokens > 0 and first.prefix_cache != "memo"
            # the robot's second, identical greedy question is answered from the memo
            assert repeat.prefix_cache == "memo" and repeat.prompt_eval_tokens == 0
            assert repeat.text == first.text
            for _kind, out in outs:
                assert out.text.startswith((" yes", " no")), out.text
            outs[:] = outs[:3]
        for rid, outs in results.items():
            for _kind, out in outs:
                assert out.prompt_eval_tokens > 0 and out.prefix_cache, (rid, out)
        calls = [out for outs in results.values() for _, out in outs]
        # each prefix is evaluated once (a miss) at most; every other call only its suffix
        misses = [o for o in calls if o.prefix_cache == "miss"]
        assert len(misses) <= 2
        reused = [o for o in calls if o.prefix_cache in ("restored", "live")]
        assert len(reused) >= 4
        assert all(o.prompt_eval_tokens < o.prompt_tokens / 3 for o in reused), [
            (o.prefix_cache, o.prompt_eval_tokens, o.prompt_tokens) for o in calls]
        assert any(o.prefix_cache == "restored" for o in calls)   # interleaving did evict
        # the diagnostics topic reports the service's counters
        diag = _one_diagnostics(domain)
        assert diag["served"]["ok"] >= 6 and "queue_length" in diag
        assert diag["memo"]["hits"] >= 2
        assert diag["prefix_cache"]["entries"] >= 2
    finally:
        for client in clients.values():
            client.close()


def _one_diagnostics(domain: int, timeout: float = 30.0) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from help_common import names
    from help_common.qos import DIAGNOSTICS_QOS

    context = Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    node = rclpy.create_node("diag_probe", context=context)
    got: list[dict] = []
    node.create_subscription(String, names.LLM_DIAGNOSTICS,
                             lambda m: got.append(json.loads(m.data)), DIAGNOSTICS_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.2)
        assert got, "no diagnostics message"
        return got[-1]
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


def test_a_burst_far_beyond_the_queue_is_answered_request_by_request(process_group,
                                                                     ros_domain):
    """Issue #27: 64 concurrent long requests left 53 unanswered. Here 60 concurrent requests
    from 6 clients (a queue of 40, 8 per client) through the real node with its test stand-in
    model: every one is answered (OK, TIMEOUT at its deadline, or REFUSED with the reason), and
    soon. Before the fix 41 callbacks blocked 16 executor threads and the DDS history of 10
    overwrote the rest."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from help_common import names
    from help_msgs.srv import Generate
    from warehouse_testing import TestNode, predicate, wait_for

    proc = process_group.start(
        "llm_node", [sys.executable, "-m", "help_agent.llm_node", "--ros-args", "-r",
                     "__ns:=/llm", "-p", "model_path:=test:stand-in", "-p", "max_queue:=40",
                     "-p", "max_per_client:=8"],
        env={**process_group.env, "WAREHOUSE_HELP_TEST_FAULTS": "1"})
    tn = TestNode(ros_domain, "llm_burst")
    try:
        qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        client = tn.node.create_client(Generate, names.LLM_SERVICE, qos_profile=qos)
        wait_for(tn, predicate("the llm service", client.service_is_ready), timeout=60,
                 processes=[proc])
        n, timeout = 60, 3.0
        futures = []
        start = time.monotonic()
        for i in range(n):
            # 40 steps of the stand-in = 2 s: most queued requests cannot finish in time
            request = Generate.Request(client_id=f"robot_{i % 6}", prefix="p" * 40,
                                       suffix=f" request {i}", max_tokens=40,
                                       timeout=timeout)
            futures.append(client.call_async(request))
        wait_for(tn, predicate("every request answered",
                               lambda: all(f.done() for f in futures)),
                 timeout=timeout + 20, processes=[proc])
        elapsed = time.monotonic() - start
        results = [f.result() for f in futures]
        statuses = [r.status for r in results]
        # 40 wait in the queue and one is served; the rest are refused (the stand-in serves
        # one request in 2 s, so a few more may fit while the burst arrives)
        assert n - 41 - 3 <= statuses.count(Generate.Response.STATUS_REFUSED) <= n - 41
        assert statuses.count(Generate.Response.STATUS_TIMEOUT) >= 30
        refused = [r.error for r in results if r.status == Generate.Response.STATUS_REFUSED]
        assert all("queue full" in e or "per-client limit" in e for e in refused), refused
        assert any(s in (Generate.Response.STATUS_OK, Generate.Response.STATUS_TIMEOUT)
                   for s in statuses)
        assert all(r.error for r in results if r.status != Generate.Response.STATUS_OK)
        assert elapsed < timeout + 10, elapsed
        assert proc.poll() is None
    finally:
        tn.close()


def test_the_stand_in_model_needs_the_test_flag(process_group):
    env = {k: v for k, v in process_group.env.items() if k != "WAREHOUSE_HELP_TEST_FAULTS"}
    proc = process_group.start(
        "llm_node_no_flag", [sys.executable, "-m", "help_agent.llm_node", "--ros-args", "-r",
                             "__ns:=/llm", "-p", "model_path:=test:stand-in"], env=env)
    proc.expect_exit(2)
    from warehouse_testing import predicate, wait_for

    wait_for(None, predicate("llm_node to refuse to start", lambda: proc.poll() is not None),
             timeout=60)
    assert proc.poll() == 2 and "needs WAREHOUSE_HELP_TEST_FAULTS=1" in proc.log_text()
