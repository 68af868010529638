"""llm_service core with a fake engine: fairness, deadlines, prefix cache, grammar cache."""

from __future__ import annotations

import threading
import time

import pytest

from help_agent import llm_service
from help_agent.llm_service import Completion, FairQueue, LlmService, PrefixCache, Request, Ticket


class FakeEngine:
    """Tokens are characters; evaluation costs nothing; ``gate`` holds a completion."""

    def __init__(self) -> None:
        self.live: list[int] = []
        self.evaluated: list[int] = []        # how many tokens each complete() evaluated
        self.served: list[str] = []           # client order, from the suffix's first word
        self.compiled: list[str] = []
        self.loads = 0
        self.gate = threading.Event()
        self.gate.set()
        self.started = threading.Event()
        self.step_delay = 0.0

    def tokenize_prompt(self, text: str) -> list[int]:
        return [ord(c) for c in text]

    def live_tokens(self) -> list[int]:
        return list(self.live)

    def evaluate_prefix(self, tokens) -> int:
        self.live = list(tokens)
        return len(self.live)

    def save_prefix_state(self):
        return list(self.live), len(self.live) * 10

    def load_prefix_state(self, state, tokens) -> None:
        self.loads += 1
        self.live = list(state)

    def compile_grammar(self, gbnf: str):
        if "bad" in gbnf:
            raise ValueError("cannot parse")
        self.compiled.append(gbnf)
        return ("compiled", gbnf)

    def complete(self, prompt, *, grammar, max_tokens, stop, temperature, seed, should_stop):
        self.started.set()
        self.gate.wait(10)
        tokens = self.tokenize_prompt(prompt)
        common = 0
        for a, b in zip(self.live, tokens, strict=False):
            if a != b:
                break
            common += 1
        self.evaluated.append(len(tokens) - common)
        self.live = tokens
        self.served.append(prompt.rsplit("|", 1)[-1].split()[0])
        cut = False
        for _ in range(max_tokens):
            if should_stop():
                cut = True
                break
            time.sleep(self.step_delay)
        return Completion("ok", len(tokens), len(tokens) - common, max_tokens, cut)


PREFIX_A = "A" * 100 + "|"
PREFIX_B = "B" * 100 + "|"


def req(client: str, prefix: str = PREFIX_A, *, timeout: float = 10.0, grammar: str = "",
        max_tokens: int = 4) -> Request:
    return Request(client, prefix, f"{client} asks", grammar, max_tokens, (), 0.0, 0, timeout)


@pytest.fixture
def engine():
    return FakeEngine()


@pytest.fixture
def service(engine):
    """The queue and cache mechanics, with identical requests really served each time."""
    svc = LlmService(engine, min_prefix_tokens=8, memo_entries=0)
    yield svc
    svc.close()


@pytest.fixture
def memo_service(engine):
    svc = LlmService(engine, min_prefix_tokens=8, memo_entries=2)
    yield svc
    svc.close()


def wait_all(tickets: list[Ticket], timeout: float = 10.0) -> list[llm_service.Result]:
    results = [t.wait(timeout) for t in tickets]
    assert all(r is not None for r in results), "a request was never answered"
    return results


def test_fair_queue_round_robin_across_clients():
    q = FairQueue()
    for client, n in (("a", 3), ("b", 1), ("c", 2)):
        for i in range(n):
            q.push(Ticket(req(client), 0.0, 10.0, 0, result=None))
            q._queues[client][-1].request.suffix = f"{client}{i}"
    order = [q.pop().request.suffix for _ in range(len(q))]
    assert order == ["a0", "b0", "c0", "a1", "c1", "a2"]
    assert q.pop() is None


def test_queue_refuses_when_full(engine):
    engine.gate.clear()
    svc = LlmService(engine, max_queue=2)
    try:
        first = svc.submit(req("a"))
        assert engine.started.wait(5)                     # the worker holds the first one
        queued = [svc.submit(req("b")), svc.submit(req("c"))]
        refused = svc.submit(req("d"))
        assert refused.done.is_set() and refused.result.status == llm_service.REFUSED
        assert "queue full" in refused.result.error
        engine.gate.set()
        assert [r.status for r in wait_all([first, *queued])] == [llm_service.OK] * 3
    finally:
        svc.close()


def test_interleaved_clients_are_served_round_robin(engine, service):
    engine.gate.clear()
    blocker = service.submit(req("z"))
    assert engine.started.wait(5)
    tickets = [service.submit(req(c)) for c in ("a", "a", "a", "b", "c")]
    assert tickets[-1].queue_length == 5                 # 4 waiting + the one in the model
    engine.gate.set()
    wait_all([blocker, *tickets])
    assert engine.served == ["z", "a", "b", "c", "a", "a"]
    stats = service.stats()
    assert stats["served"]["ok"] == 6 and stats["queue_length"] == 0
    assert stats["latency_s"]["n"] == 6


def test_a_request_whose_deadline_passes_in_the_queue_is_answered_timeout(engine):
    now = [1000.0]                                        # a clock the test moves itself
    service = LlmService(engine, min_prefix_tokens=8, clock=lambda: now[0])
    try:
        engine.gate.clear()
        blocker = service.submit(req("a", timeout=10.0))
        assert engine.started.wait(5)
        late = service.submit(req("b", timeout=0.2))
        assert late.wait(0.05) is None                    # still waiting behind the blocker
        now[0] += 0.3                                     # its deadline passes meanwhile
        engine.gate.set()
        blocked, timed_out = wait_all([blocker, late])
    finally:
        service.close()
    assert blocked.status == llm_service.OK
    assert timed_out.status == llm_service.TIMEOUT and "queue" in timed_out.error
    assert engine.served == ["a"]                         # nothing was evaluated for b
    assert service.stats()["served"]["timeout"] == 1


def test_generation_is_cut_at_the_deadline(engine, service):
    engine.step_delay = 0.05
    start = time.monotonic()
    result = wait_all([service.submit(req("a", timeout=0.3, max_tokens=1000))])[0]
    assert result.status == llm_service.TIMEOUT and "during generation" in result.error
    assert time.monotonic() - start < 2.0


def test_prefix_states_survive_interleaving(engine, service):
    """A, B, A, B: the second A and B restore their saved prefix and evaluate only the suffix."""
    results = [wait_all([service.submit(req(c, p))])[0]
               for c, p in (("a", PREFIX_A), ("b", PREFIX_B), ("a", PREFIX_A), ("b", PREFIX_B),
                            ("b", PREFIX_B))]
    assert [r.prefix_cache for r in results] == ["miss", "miss", "restored", "restored", "live"]
    suffix = len("a asks")
    expected = [len(PREFIX_A) + suffix] * 2 + [suffix] * 2 + [0]
    assert [r.prompt_eval_tokens for r in results] == expected
    assert all(r.prompt_tokens == len(PREFIX_A) + suffix for r in results)
    assert engine.loads == 2
    stats = service.stats()
    assert stats["prefix_cache"]["entries"] == 2 and stats["prefix_cache"]["restored"] == 2


def test_prefix_cache_is_lru_by_count_and_bytes():
    cache = PrefixCache(max_entries=2, max_bytes=100)
    cache.put("a", [1], "sa", 40)
    cache.put("b", [2], "sb", 40)
    assert cache.get("a") is not None                     # a is now the most recent
    cache.put("c", [3], "sc", 40)                         # over both limits: b goes
    assert "b" not in cache and "a" in cache and "c" in cache
    cache.put("huge", [4], "sh", 1000)                    # larger than the cache: not kept
    assert "huge" not in cache and cache.bytes == 80 and cache.evictions == 1


def test_grammars_are_compiled_once_and_bad_ones_fail_fast(engine, service):
    good = "root ::= \"x\""
    results = wait_all([service.submit(req("a", grammar=good)) for _ in range(3)])
    assert all(r.status == llm_service.OK for r in results)
    assert engine.compiled == [good]
    bad = wait_all([service.submit(req("a", grammar="bad")) for _ in range(2)])
    assert all(r.status == llm_service.ERROR and "invalid grammar" in r.error for r in bad)
    assert engine.compiled == [good] and service.stats()["grammars"] == 1


@pytest.mark.parametrize("field,value,why", [
    ("client_id", "", "client_id"),
    ("max_tokens", 0, "max_tokens"),
    ("timeout", 0.0, "timeout"),
    ("stop", ("",), "stop"),
    ("suffix", "x" * 70_000, "longer"),
])
def test_invalid_requests_are_refused_at_the_boundary(service, field, value, why):
    bad = req("a")
    setattr(bad, field, value)
    if field == "suffix":
        bad.prefix = ""
    ticket = service.submit(bad)
    assert ticket.done.is_set() and ticket.result.status == llm_service.REFUSED
    assert why in ticket.result.error


def test_an_engine_failure_answers_error_and_the_worker_goes_on(engine, service):
    def broken(*_a, **_k):
        raise RuntimeError("llama exploded")

    engine.complete, original = broken, engine.complete
    result = wait_all([service.submit(req("a"))])[0]
    assert result.status == llm_service.ERROR and "llama exploded" in result.error
    engine.complete = original
    assert wait_all([service.submit(req("a"))])[0].status == llm_service.OK


def test_close_answers_queued_requests(engine):
    engine.gate.clear()
    svc = LlmService(engine)
    first = svc.submit(req("a"))
    assert engine.started.wait(5)
    queued = svc.submit(req("b"))
    closer = threading.Thread(target=svc.close, kwargs={"timeout": 5.0})
    closer.start()
    result = queued.wait(5)
    assert result is not None and result.status == llm_service.REFUSED
    engine.gate.set()
    closer.join(10)
    assert first.wait(5) is not None


def test_an_identical_greedy_request_is_answered_from_the_memo(engine, memo_service):
    first = wait_all([memo_service.submit(req("a"))])[0]
    again = memo_service.submit(req("a"))
    assert again.done.is_set(), "a remembered answer is given at once, without queueing"
    assert again.result.status == llm_service.OK and again.result.text == first.text
    assert again.result.prefix_cache == "memo" and again.result.prompt_eval_tokens == 0
    assert again.result.completion_tokens == first.completion_tokens
    assert len(engine.evaluated) == 1
    assert memo_service.stats()["memo"] == {"entries": 1, "hits": 1}


def test_the_memo_also_answers_requests_that_queued_behind_their_twin(engine, memo_service):
    """Six robots of one kind ask at once: the model answers the first, the rest wait for it."""
    engine.gate.clear()
    tickets = [memo_service.submit(Request(f"r{i}", PREFIX_A, "same question", "", 4, (),
                                           0.0, 0, 10.0)) for i in range(6)]
    assert engine.started.wait(5)
    engine.gate.set()
    results = wait_all(tickets)
    assert all(r.status == llm_service.OK and r.text == "ok" for r in results)
    assert len(engine.evaluated) == 1
    assert [r.prefix_cache for r in results].count("memo") == 5


@pytest.mark.parametrize("change", ["suffix", "grammar", "max_tokens", "stop", "temperature"])
def test_requests_that_differ_or_sample_are_served_by_the_model(engine, memo_service, change):
    base = req("a")
    other = req("a")
    setattr(other, change, {"suffix": "a asks again", "grammar": "root ::= \"x\"",
                            "max_tokens": 5, "stop": ("\n",), "temperature": 0.7}[change])
    wait_all([memo_service.submit(base)])
    result = wait_all([memo_service.submit(other)])[0]
    assert result.prefix_cache != "memo" and len(engine.evaluated) == 2
    if change == "temperature":                  # a sampled answer is never remembered either
        result = wait_all([memo_service.submit(other)])[0]
        assert result.prefix_cache != "memo" and len(engine.evaluated) == 3


def test_failed_answers_are_not_remembered_and_the_memo_is_bounded(engine, memo_service):
    engine.step_delay = 0.05
    cut = wait_all([memo_service.submit(req("a", timeout=0.2, max_tokens=100))])[0]
    assert cut.status == llm_service.TIMEOUT
    engine.step_delay = 0.0
    retry = wait_all([memo_service.submit(req("a", timeout=10.0, max_tokens=100))])[0]
    assert retry.status == llm_service.OK and retry.prefix_cache != "memo"
    for client in ("b", "c", "d"):                # two entries at most: the oldest go first
        wait_all([memo_service.submit(req(client))])
    assert memo_service.stats()["memo"]["entries"] == 2
    served = len(engine.evaluated)
    assert wait_all([memo_service.submit(req("b"))])[0].prefix_cache != "memo"
    assert wait_all([memo_service.submit(req("d"))])[0].prefix_cache == "memo"
    assert len(engine.evaluated) == served + 1


# ---------------------------------------------------------------------- floods (issue #27)


def test_one_client_is_bounded_while_the_others_still_get_in(engine):
    engine.gate.clear()
    svc = LlmService(engine, max_queue=8, max_per_client=2, memo_entries=0)
    try:
        blocker = svc.submit(req("z"))
        assert engine.started.wait(5)
        flood = [svc.submit(req("flood")) for _ in range(6)]
        other = svc.submit(req("other"))
        refused = [t for t in flood if t.done.is_set()]
        assert len(refused) == 4 and all(t.result.status == llm_service.REFUSED
                                         and "per-client limit" in t.result.error
                                         for t in refused)
        assert not other.done.is_set()                    # queued, not refused
        engine.gate.set()
        results = wait_all([blocker, other, *flood])
        assert [r.status for r in results[:2]] == [llm_service.OK] * 2
    finally:
        svc.close()


def test_every_request_of_a_burst_is_answered_by_its_deadline(engine):
    """The engine holds one long generation: the queued requests are answered TIMEOUT at their
    deadline (not when the worker gets to them), the ones beyond the queue REFUSED at once."""
    engine.gate.clear()
    svc = LlmService(engine, max_queue=4, max_per_client=4, memo_entries=0)
    results: list = [None] * 20
    try:
        blocker = svc.submit(req("z", timeout=30.0))
        assert engine.started.wait(5)
        start = time.monotonic()
        tickets = [svc.submit(req(f"c{i % 5}", timeout=0.5)) for i in range(20)]

        def answer(i: int) -> None:
            results[i] = svc.answer(tickets[i], margin=0.5)

        threads = [threading.Thread(target=answer, args=(i,)) for i in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        elapsed = time.monotonic() - start
        statuses = [r.status for r in results]
        assert statuses.count(llm_service.REFUSED) == 16
        assert statuses.count(llm_service.TIMEOUT) == 4
        assert all("queue" in r.error for r in results)
        assert elapsed < 3.0                              # at the deadline, not after the blocker
        assert svc.stats()["queue_length"] == 0
        engine.gate.set()
        assert svc.answer(blocker).status == llm_service.OK
        assert engine.served == ["z"]                     # the expired ones were never started
    finally:
        engine.gate.set()
        svc.close()


def test_a_running_request_past_its_deadline_is_cut_and_answered(engine, service):
    engine.step_delay = 0.05
    ticket = service.submit(req("a", timeout=0.3, max_tokens=1000))
    start = time.monotonic()
    result = service.answer(ticket, margin=2.0)
    assert result.status == llm_service.TIMEOUT and time.monotonic() - start < 2.0


def test_the_grammar_cache_is_lru_bounded(engine):
    svc = LlmService(engine, memo_entries=0, grammar_entries=3)
    try:
        for i in range(10):
            assert svc.answer(svc.submit(req("a", grammar=f"root ::= \"{i}\""))).status == 0
        assert svc.stats()["grammars"] == 3
        assert svc.answer(svc.submit(req("a", grammar="root ::= \"9\""))).status == 0
        assert len(engine.compiled) == 10                 # the newest was still cached
        for i in range(10):
            svc.answer(svc.submit(req("a", grammar=f"bad {i}")))
        assert len(svc._grammar_errors) == 3              # noqa: SLF001
    finally:
        svc.close()


def test_the_stand_in_engine_answers_and_stops_at_its_deadline():
    svc = LlmService(llm_service.StandInEngine(step=0.01), memo_entries=0)
    try:
        ok = svc.answer(svc.submit(req("a", max_tokens=3)))
        assert ok.status == llm_service.OK and ok.completion_tokens == 3
        cut = svc.answer(svc.submit(req("a", max_tokens=1000, timeout=0.2)))
        assert cut.status == llm_service.TIMEOUT
    finally:
        svc.close()


def test_a_long_generation_is_cut_after_its_turn_when_another_client_waits():
    """Issue #27: a flooding client's long generations delayed a genuine call 34 s; with a
    turn limit the genuine call waits one turn at most."""
    svc = LlmService(llm_service.StandInEngine(step=0.01), memo_entries=0,
                     max_turn_seconds=0.3)
    try:
        hog = svc.submit(req("flooder", max_tokens=1000, timeout=60.0))   # 10 s of tokens
        started = time.monotonic()
        genuine = svc.submit(req("picker_1", max_tokens=3, timeout=60.0))
        cut = svc.answer(hog)
        assert cut.status == llm_service.TIMEOUT and "turn" in cut.error
        ok = svc.answer(genuine)
        assert ok.status == llm_service.OK and ok.completion_tokens == 3
        assert time.monotonic() - started < 5.0, "the genuine call waited out the hog"
    finally:
        svc.close()


def test_a_long_generation_alone_is_not_cut_by_the_turn_limit():
    svc = LlmService(llm_service.StandInEngine(step=0.01), memo_entries=0,
                     max_turn_seconds=0.1)
    try:
        ok = svc.answer(svc.submit(req("a", max_tokens=40, timeout=30.0)))   # 0.4 s alone
        assert ok.status == llm_service.OK and ok.completion_tokens == 40
    finally:
        svc.close()
