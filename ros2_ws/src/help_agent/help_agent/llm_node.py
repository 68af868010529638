"""``llm_node``: the fleet's one language model, served as ``help_msgs/srv/Generate``.

Why one node: six robots that each load the model compete for the cores and evaluate their long
few-shot prompts from scratch (~16 s a call on two cores); one model that keeps the KV state of
every prompt prefix answers in a fraction of that. Thin node: queueing, fairness, deadlines and
the prefix cache live in ``help_agent.llm_service`` (tested without ROS); this node validates
requests at the boundary, waits for each answer with a deadline and publishes the service's
statistics as JSON on ``/llm/diagnostics``.

Every request is answered (issue #27: 53 of 64 concurrent requests were never answered). Why
they were lost: each service callback blocks its executor thread until its answer, so with 16
threads the 17th request waited in the service's DDS reader, whose default history keeps only
the last 10 requests; the rest were overwritten unseen. Now the executor has a thread for every
request the queue can hold plus spare ones (a refusal takes a spare thread for microseconds),
the service's reader keeps a deep history, the queue is bounded overall and per client (refused
at once with the reason), and a queued request is answered TIMEOUT at its deadline even while
the engine is busy with another (``LlmService.answer``).

    python -m help_agent.llm_node --ros-args -r __ns:=/llm -p n_threads:=2
"""

from __future__ import annotations

import json
import math
import os
import threading
import time

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from help_agent import llm_service
from help_agent.llm import LanguageModelError, LlamaCppModel
from help_agent.parameters import TEST_FAULTS_ENV
from help_common import names
from help_common.node_main import spin_node
from help_common.qos import DIAGNOSTICS_QOS
from help_msgs.srv import Generate

#: Extra seconds the service callback waits beyond the request's own deadline (the worker
#: answers ``timeout`` itself; this only guards against a stuck engine).
WAIT_MARGIN = 2.0
#: Executor threads beyond the queue's capacity: they take refused requests off the wire.
SPARE_THREADS = 8
#: History of the service's request reader: requests that arrive while every thread is busy
#: wait there instead of overwriting each other (the default keeps 10).
REQUEST_DEPTH = 1000
#: TEST ONLY model_path (with the test flag): ``llm_service.StandInEngine``, no model needed.
STAND_IN_MODEL = "test:stand-in"

PARAMETERS = {
    "model_path": ("", "GGUF model ('' = Gemma 3 270M from its PyPI package)"),
    "n_ctx": (2048, "llama.cpp context length (one prompt at a time)"),
    "n_threads": (0, "llama.cpp threads (0 = every core)"),
    "max_queue": (64, "requests waiting at most; more are refused"),
    "max_per_client": (16, "requests of one client_id waiting at most; more are refused"),
    "max_turn_seconds": (10.0, "a generation running this long while another client waits is "
                              "cut (TIMEOUT); 0 = no limit"),
    "cache_entries": (16, "prompt prefixes whose KV state is kept (LRU)"),
    "cache_mb": (512, "memory for saved prefix states (MiB)"),
    "memo_entries": (256, "greedy answers remembered by request (0 = off)"),
    "default_timeout": (30.0, "deadline of a request that names none (s)"),
    "max_timeout": (300.0, "longest deadline accepted (s)"),
    "default_max_tokens": (64, "max_tokens of a request that names none"),
    "diagnostics_period": (1.0, "seconds between diagnostics messages"),
}


class LlmNode(Node):
    """Generate server around one ``LlmService``."""

    def __init__(self) -> None:
        super().__init__(names.LLM_NODE_NAME)
        for name, (default, _description) in PARAMETERS.items():
            self.declare_parameter(name, default)
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.default_timeout = float(p["default_timeout"])
        self.max_timeout = float(p["max_timeout"])
        self.default_max_tokens = int(p["default_max_tokens"])
        if self.default_timeout <= 0 or self.max_timeout < self.default_timeout:
            raise SystemExit("llm_node: need 0 < default_timeout <= max_timeout")
        max_queue, max_per_client = int(p["max_queue"]), int(p["max_per_client"])
        if max_queue < 1 or max_per_client < 1:
            raise SystemExit("llm_node: need max_queue >= 1 and max_per_client >= 1")
        turn = float(p["max_turn_seconds"])
        if not math.isfinite(turn) or turn < 0:
            raise SystemExit("llm_node: need a finite max_turn_seconds >= 0 (0 = no limit)")
        #: one thread per request that can wait (queued + the one served) plus spare ones
        self.executor_threads = max_queue + 1 + SPARE_THREADS
        started = time.perf_counter()
        model = self._load_model(p)
        self.model_name = model.name
        self.service = llm_service.LlmService(
            model, max_queue=max_queue, cache_entries=int(p["cache_entries"]),
            cache_bytes=int(p["cache_mb"]) * 1024 * 1024,
            memo_entries=max(0, int(p["memo_entries"])), max_per_client=max_per_client,
            max_turn_seconds=float(p["max_turn_seconds"]) or None)
        group = ReentrantCallbackGroup()
        self._diag_pub = self.create_publisher(String, names.LLM_DIAGNOSTICS, DIAGNOSTICS_QOS)
        qos = QoSProfile(depth=REQUEST_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self._srv = self.create_service(Generate, names.LLM_SERVICE, self._on_generate,
                                        qos_profile=qos, callback_group=group)
        # its own group: the diagnostics never wait behind blocked service callbacks
        self._diag_timer = self.create_timer(float(p["diagnostics_period"]), self._publish_stats,
                                             callback_group=MutuallyExclusiveCallbackGroup())
        self._in_flight = 0
        self._lock = threading.Lock()
        self.get_logger().info(
            f"serving {model.name} on {names.LLM_SERVICE} (loaded in "
            f"{time.perf_counter() - started:.1f} s)")

    def _load_model(self, p: dict):
        if str(p["model_path"]) == STAND_IN_MODEL:
            if os.environ.get(TEST_FAULTS_ENV, "") != "1":
                raise SystemExit(f"llm_node: model_path {STAND_IN_MODEL} needs "
                                 f"{TEST_FAULTS_ENV}=1")
            return llm_service.StandInEngine()
        try:
            return LlamaCppModel(str(p["model_path"]) or None, n_ctx=int(p["n_ctx"]),
                                 n_threads=int(p["n_threads"]) or None)
        except LanguageModelError as exc:
            raise SystemExit(f"llm_node: {exc}") from None

    def _on_generate(self, request: Generate.Request,
                     response: Generate.Response) -> Generate.Response:
        timeout = float(request.timeout)
        timeout = timeout if math.isfinite(timeout) and timeout > 0 else self.default_timeout
        req = llm_service.Request(
            client_id=str(request.client_id), prefix=str(request.prefix),
            suffix=str(request.suffix), grammar=str(request.grammar),
            max_tokens=int(request.max_tokens) or self.default_max_tokens,
            stop=tuple(str(s) for s in request.stop), temperature=float(request.temperature),
            seed=int(request.seed), timeout=min(timeout, self.max_timeout))
        with self._lock:
            self._in_flight += 1
        try:
            ticket = self.service.submit(req)
            result = self.service.answer(ticket, WAIT_MARGIN)
        except Exception as exc:  # noqa: BLE001 - a request is answered, never left unanswered
            result = llm_service.Result(llm_service.ERROR, error=f"{type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._in_flight -= 1
        if result.status == llm_service.REFUSED:
            self.get_logger().warning(f"refused a request of {req.client_id!r}: {result.error}",
                                      throttle_duration_sec=5.0)
        elif result.status != llm_service.OK:
            self.get_logger().warning(
                f"{llm_service.STATUS_NAMES[result.status]} for {req.client_id!r}: "
                f"{result.error}", throttle_duration_sec=5.0)
        response.status = result.status
        response.error = result.error
        response.text = result.text
        response.prompt_tokens = result.prompt_tokens
        response.prompt_eval_tokens = result.prompt_eval_tokens
        response.completion_tokens = result.completion_tokens
        response.prefix_cache = result.prefix_cache
        response.queue_seconds = float(result.queue_seconds)
        response.prefix_seconds = float(result.prefix_seconds)
        response.generate_seconds = float(result.generate_seconds)
        response.queue_length = int(result.queue_length)
        return response

    def _publish_stats(self) -> None:
        stats = self.service.stats()
        stats["model"] = self.model_name
        stats["in_flight"] = self._in_flight
        self._diag_pub.publish(String(data=json.dumps(stats, sort_keys=True)))

    def close(self) -> None:
        self.service.close()


def main(args: list[str] | None = None) -> None:
    spin_node(LlmNode, args, before_destroy=lambda node: node.close(),
              executor_factory=lambda node: MultiThreadedExecutor(
                  num_threads=node.executor_threads))


if __name__ == "__main__":
    main()
