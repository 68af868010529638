"""The core of ``llm_node``: one model shared by the fleet, fair queue, deadlines, prefix cache.

Why: six robot processes that each load the model and evaluate ~700-token few-shot prompts from
scratch on two cores take ~16 s per call; one model that keeps the KV state of every fixed prompt
prefix it has seen evaluates only the per-call suffix (~0.5 s). This module holds everything
except ROS, so it is tested with a fake engine:

* ``FairQueue``: per-client FIFO queues served round-robin, so one chatty robot cannot starve
  the others; bounded in size overall and per client (a flood of one client is refused,
  "per-client limit", while the others still get in).
* ``PrefixCache``: saved engine states keyed by prefix text, LRU by count and bytes, so
  interleaved requests of different robots and prompt kinds do not evict each other.
* ``AnswerMemo``: greedy (temperature 0) answers keyed by the whole request, so robots of one
  kind that ask the same question in the same round (same prompt, grammar and limits) get the
  answer the model already produced for it instead of queueing behind it; greedy decoding is a
  function of its prompt, so the answer is the one the model would give again.
* ``LlmService``: one worker thread that takes the next request, answers ``timeout`` if its
  deadline passed while queued (or stops the generation when it passes meanwhile), restores or
  evaluates its prefix, compiles its grammar once (compiled grammars LRU-bounded), completes,
  and keeps statistics. ``answer`` is how a caller waits: every request gets a result by its
  deadline (plus a margin only when the engine is mid-generation), queued or not.

The engine (``Engine`` protocol) is ``help_agent.llm.LlamaCppModel`` in the node.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

OK, TIMEOUT, ERROR, REFUSED = 0, 1, 2, 3
STATUS_NAMES = {OK: "ok", TIMEOUT: "timeout", ERROR: "error", REFUSED: "refused"}

#: Limits of what one request may ask for (checked at the boundary, before queueing).
MAX_PROMPT_CHARS = 60_000
MAX_GRAMMAR_CHARS = 60_000
MAX_STOP_STRINGS = 8
MAX_CLIENT_ID = 64
#: Compiled grammars (and grammar errors) kept, least recently used evicted first.
GRAMMAR_ENTRIES = 32


@dataclass(frozen=True)
class Completion:
    """What the engine returns for one completion of an already prepared prefix."""

    text: str
    prompt_tokens: int
    prompt_eval_tokens: int
    completion_tokens: int
    stopped_by_deadline: bool = False


class Engine(Protocol):
    """A model that can evaluate a prefix, save/restore its state and complete a prompt."""

    def tokenize_prompt(self, text: str) -> list[int]: ...

    def live_tokens(self) -> Sequence[int]: ...

    def evaluate_prefix(self, tokens: Sequence[int]) -> int: ...

    def save_prefix_state(self) -> tuple[Any, int]: ...

    def load_prefix_state(self, state: Any, tokens: Sequence[int]) -> None: ...

    def compile_grammar(self, gbnf: str) -> Any: ...

    def complete(self, prompt: str, *, grammar: Any, max_tokens: int, stop: Sequence[str],
                 temperature: float, seed: int | None,
                 should_stop: Callable[[], bool]) -> Completion: ...


@dataclass
class Request:
    """One generation request as it arrived (already validated)."""

    client_id: str
    prefix: str
    suffix: str
    grammar: str = ""
    max_tokens: int = 64
    stop: tuple[str, ...] = ()
    temperature: float = 0.0
    seed: int | None = 0
    timeout: float = 30.0


@dataclass
class Result:
    """The answer to one request, with the timings the benchmarks report."""

    status: int
    text: str = ""
    error: str = ""
    prompt_tokens: int = 0
    prompt_eval_tokens: int = 0
    completion_tokens: int = 0
    prefix_cache: str = ""
    queue_seconds: float = 0.0
    prefix_seconds: float = 0.0
    generate_seconds: float = 0.0
    queue_length: int = 0


@dataclass
class Ticket:
    """A queued request: the caller waits on ``done`` (with its own deadline)."""

    request: Request
    received: float
    deadline: float
    queue_length: int
    done: threading.Event = field(default_factory=threading.Event)
    result: Result | None = None
    cancelled: bool = False

    def wait(self, timeout: float) -> Result | None:
        """The result, or ``None`` when ``timeout`` seconds pass first."""
        return self.result if self.done.wait(timeout) else None


def validate(request: Request) -> str:
    """'' when the request is usable, else why not (refused before it is queued)."""
    if not request.client_id or len(request.client_id) > MAX_CLIENT_ID:
        return f"client_id must be 1..{MAX_CLIENT_ID} characters"
    if not (request.prefix or request.suffix):
        return "empty prompt"
    if len(request.prefix) + len(request.suffix) > MAX_PROMPT_CHARS:
        return f"prompt longer than {MAX_PROMPT_CHARS} characters"
    if len(request.grammar) > MAX_GRAMMAR_CHARS:
        return f"grammar longer than {MAX_GRAMMAR_CHARS} characters"
    if not 1 <= request.max_tokens <= 1024:
        return "max_tokens must be in 1..1024"
    if len(request.stop) > MAX_STOP_STRINGS or any(not s for s in request.stop):
        return f"at most {MAX_STOP_STRINGS} non-empty stop strings"
    if not 0.0 <= request.temperature <= 2.0:
        return "temperature must be in 0..2"
    if not request.timeout > 0.0:
        return "timeout must be > 0"
    return ""


class FairQueue:
    """Per-client FIFO queues served round-robin (a client's next request waits its turn)."""

    def __init__(self, max_size: int = 64, max_per_client: int | None = None) -> None:
        self.max_size = max_size
        self.max_per_client = max_size if max_per_client is None else max_per_client
        self._queues: OrderedDict[str, deque[Ticket]] = OrderedDict()
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def refusal(self, ticket: Ticket) -> str:
        """Why ``ticket`` cannot be queued now ('' when it can)."""
        if self._size >= self.max_size:
            return f"queue full ({self.max_size} requests)"
        queued = len(self._queues.get(ticket.request.client_id, ()))
        if queued >= self.max_per_client:
            return (f"per-client limit ({self.max_per_client} requests of "
                    f"{ticket.request.client_id!r} queued)")
        return ""

    def push(self, ticket: Ticket) -> bool:
        """Queue ``ticket``; ``False`` when the queue (or the client's share) is full."""
        if self.refusal(ticket):
            return False
        self._queues.setdefault(ticket.request.client_id, deque()).append(ticket)
        self._size += 1
        return True

    def remove(self, ticket: Ticket) -> bool:
        """Take ``ticket`` out of the queue; ``False`` when it is not queued (any more)."""
        items = self._queues.get(ticket.request.client_id)
        if not items or ticket not in items:
            return False
        items.remove(ticket)
        if not items:
            del self._queues[ticket.request.client_id]
        self._size -= 1
        return True

    def pop(self) -> Ticket | None:
        """The oldest request of the client whose turn it is; that client goes to the back."""
        while self._queues:
            client, items = next(iter(self._queues.items()))
            ticket = items.popleft()
            del self._queues[client]
            if items:
                self._queues[client] = items          # re-inserted at the end: next turn later
            self._size -= 1
            return ticket
        return None

    def others_waiting(self, client_id: str) -> bool:
        """Whether a client other than ``client_id`` has a request queued."""
        return any(client != client_id for client in self._queues)

    def drain(self) -> list[Ticket]:
        out = [t for items in self._queues.values() for t in items]
        self._queues.clear()
        self._size = 0
        return out


@dataclass
class _Saved:
    tokens: tuple[int, ...]
    state: Any
    nbytes: int


class PrefixCache:
    """Engine states per prefix text, least recently used evicted first (by count and bytes)."""

    def __init__(self, max_entries: int = 16, max_bytes: int = 512 * 1024 * 1024) -> None:
        self.max_entries = max_entries
        self.max_bytes = max_bytes
        self._items: OrderedDict[str, _Saved] = OrderedDict()
        self.bytes = 0
        self.evictions = 0

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, prefix: str) -> bool:
        return prefix in self._items

    def get(self, prefix: str) -> _Saved | None:
        saved = self._items.get(prefix)
        if saved is not None:
            self._items.move_to_end(prefix)
        return saved

    def put(self, prefix: str, tokens: Sequence[int], state: Any, nbytes: int) -> None:
        old = self._items.pop(prefix, None)
        if old is not None:
            self.bytes -= old.nbytes
        if nbytes > self.max_bytes:
            return                                   # too large to keep; still served live
        self._items[prefix] = _Saved(tuple(tokens), state, nbytes)
        self.bytes += nbytes
        while len(self._items) > self.max_entries or self.bytes > self.max_bytes:
            _, dropped = self._items.popitem(last=False)
            self.bytes -= dropped.nbytes
            self.evictions += 1


MemoKey = tuple[str, str, str, int, tuple[str, ...]]


class AnswerMemo:
    """Greedy answers by request (prefix, suffix, grammar, max_tokens, stop), LRU-bounded."""

    def __init__(self, max_entries: int = 256) -> None:
        self.max_entries = max_entries
        self._items: OrderedDict[MemoKey, Result] = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    @staticmethod
    def key(request: Request) -> MemoKey | None:
        """The memo key, or ``None`` for a sampled request (its answer is not a function)."""
        if request.temperature != 0.0:
            return None
        return (request.prefix, request.suffix, request.grammar, request.max_tokens,
                request.stop)

    def get(self, request: Request) -> Result | None:
        key = self.key(request)
        found = self._items.get(key) if key is not None and self.max_entries > 0 else None
        if found is None:
            return None
        self._items.move_to_end(key)
        return Result(OK, text=found.text, prompt_tokens=found.prompt_tokens,
                      completion_tokens=found.completion_tokens, prefix_cache="memo")

    def put(self, request: Request, result: Result) -> None:
        key = self.key(request)
        if key is None or self.max_entries <= 0 or result.status != OK:
            return
        self._items[key] = result
        self._items.move_to_end(key)
        while len(self._items) > self.max_entries:
            self._items.popitem(last=False)


class LlmService:
    """One engine, one worker thread, a fair queue; ``submit`` never blocks on the model."""

    def __init__(self, engine: Engine, *, max_queue: int = 64, cache_entries: int = 16,
                 cache_bytes: int = 512 * 1024 * 1024, min_prefix_tokens: int = 32,
                 memo_entries: int = 256, clock: Callable[[], float] = time.monotonic,
                 window: int = 200, max_per_client: int | None = None,
                 grammar_entries: int = GRAMMAR_ENTRIES,
                 max_turn_seconds: float | None = None) -> None:
        self.engine = engine
        #: a generation that has run this long while another client waits is cut (answered
        #: TIMEOUT), so one client's long requests delay another's by one turn at most
        #: (issue #27: a 64-request flood made a genuine call wait 34 s); None = no limit
        self.max_turn_seconds = max_turn_seconds
        self.clock = clock
        self.min_prefix_tokens = min_prefix_tokens
        self.cache = PrefixCache(cache_entries, cache_bytes)
        self.memo = AnswerMemo(memo_entries)
        self._queue = FairQueue(max_queue, max_per_client)
        self.grammar_entries = max(1, int(grammar_entries))
        self._grammars: OrderedDict[str, Any] = OrderedDict()
        self._grammar_errors: OrderedDict[str, str] = OrderedDict()
        self._cond = threading.Condition()
        self._stopping = False
        self._busy: Ticket | None = None
        self._latencies: deque[float] = deque(maxlen=window)
        self._queue_waits: deque[float] = deque(maxlen=window)
        self.counts = {name: 0 for name in STATUS_NAMES.values()}
        self.prefix_counts = {"live": 0, "restored": 0, "miss": 0, "none": 0, "memo": 0}
        self.served_tokens = {"prompt": 0, "prompt_eval": 0, "completion": 0}
        self._thread = threading.Thread(target=self._run, name="llm-service", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ callers

    def submit(self, request: Request) -> Ticket:
        """Queue ``request``; the ticket is answered at once when it is refused."""
        now = self.clock()
        with self._cond:
            ticket = Ticket(request, now, now + request.timeout, len(self._queue)
                            + (1 if self._busy is not None else 0))
            problem = validate(request)
            if not problem and self._stopping:
                problem = "the service is shutting down"
            if not problem:
                remembered = self._answer_from_memo(ticket, queued=0.0)
                if remembered is not None:         # answered now: nothing to queue behind
                    remembered.queue_length = ticket.queue_length
                    self._finish(ticket, remembered)
                    return ticket
            if not problem:
                problem = self._queue.refusal(ticket)
            if not problem:
                self._queue.push(ticket)
            if problem:
                self._finish(ticket, Result(REFUSED, error=problem,
                                            queue_length=ticket.queue_length))
                return ticket
            self._cond.notify()
        return ticket

    def cancel(self, ticket: Ticket) -> None:
        """The caller gave up: skip the request if it is still queued, cut it if it runs."""
        ticket.cancelled = True

    def expire(self, ticket: Ticket) -> bool:
        """Answer a still queued ``ticket`` TIMEOUT now (its deadline passed while the engine
        served others); ``False`` when it is not queued (answered, or being served)."""
        with self._cond:
            if ticket.done.is_set() or not self._queue.remove(ticket):
                return False
            waited = self.clock() - ticket.received
            self._finish(ticket, Result(
                TIMEOUT, error=f"deadline passed after {waited:.2f} s in the queue",
                queue_seconds=waited, queue_length=ticket.queue_length))
            return True

    def answer(self, ticket: Ticket, margin: float = 2.0) -> Result:
        """Wait for ``ticket``'s result: by its deadline, or TIMEOUT then (queued: at once;
        mid-generation: the engine is told to stop and gets ``margin`` seconds to do so).

        Why here and not in the worker: the worker is busy with one generation while the
        deadlines of queued requests pass; their callers must not wait for it."""
        result = ticket.wait(max(0.0, ticket.deadline - self.clock()))
        if result is not None:
            return result
        self.expire(ticket)
        self.cancel(ticket)
        result = ticket.wait(margin)
        if result is None:
            result = Result(TIMEOUT, error="no answer from the model in time",
                            queue_length=ticket.queue_length)
        return result

    def stats(self) -> dict[str, Any]:
        """Queue length, busy flag, latency summary, counts and cache figures (diagnostics)."""
        with self._cond:
            lat = sorted(self._latencies)
            waits = sorted(self._queue_waits)
            return {
                "queue_length": len(self._queue),
                "busy": self._busy is not None,
                "busy_client": self._busy.request.client_id if self._busy else "",
                "served": dict(self.counts),
                "prefix_cache": {**self.prefix_counts, "entries": len(self.cache),
                                 "bytes": self.cache.bytes, "evictions": self.cache.evictions},
                "memo": {"entries": len(self.memo), "hits": self.prefix_counts["memo"]},
                "grammars": len(self._grammars),
                "per_client_limit": self._queue.max_per_client,
                "tokens": dict(self.served_tokens),
                "latency_s": _summary(lat),
                "queue_wait_s": _summary(waits),
            }

    def close(self, timeout: float = 5.0) -> None:
        """Stop the worker; queued requests are answered ``refused``."""
        with self._cond:
            self._stopping = True
            pending = self._queue.drain()
            self._cond.notify_all()
        for ticket in pending:
            self._finish(ticket, Result(REFUSED, error="the service is shutting down"))
        self._thread.join(timeout)

    # ------------------------------------------------------------------ worker

    def _answer_from_memo(self, ticket: Ticket, queued: float) -> Result | None:
        """The remembered answer to an identical greedy request (counted), or ``None``.

        Called with ``self._cond`` held: at submit, and again when a queued ticket's turn
        comes (its twin may have finished while it waited).
        """
        remembered = self.memo.get(ticket.request)
        if remembered is not None:
            self.prefix_counts["memo"] += 1
            remembered.queue_seconds = queued
        return remembered

    def _finish(self, ticket: Ticket, result: Result) -> None:
        ticket.result = result
        name = STATUS_NAMES[result.status]
        self.counts[name] = self.counts.get(name, 0) + 1
        if result.status == OK:
            self._latencies.append(self.clock() - ticket.received)
            self._queue_waits.append(result.queue_seconds)
        ticket.done.set()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._stopping and not len(self._queue):
                    self._cond.wait(1.0)
                if self._stopping:
                    return
                ticket = self._queue.pop()
                self._busy = ticket
            try:
                result = self._serve(ticket)
            except Exception as exc:  # noqa: BLE001 - an engine failure answers, never kills
                result = Result(ERROR, error=f"{type(exc).__name__}: {exc}")
            with self._cond:
                self._busy = None
                result.queue_length = ticket.queue_length
                self._finish(ticket, result)

    def _grammar(self, gbnf: str) -> Any:
        """The compiled grammar (LRU-bounded: every client may send grammars of its own)."""
        if gbnf in self._grammar_errors:
            self._grammar_errors.move_to_end(gbnf)
            raise ValueError(self._grammar_errors[gbnf])
        compiled = self._grammars.get(gbnf)
        if compiled is None:
            try:
                compiled = self.engine.compile_grammar(gbnf)
            except Exception as exc:  # noqa: BLE001 - remembered: a bad grammar fails fast
                _bounded_put(self._grammar_errors, gbnf, f"{type(exc).__name__}: {exc}",
                             self.grammar_entries)
                raise ValueError(self._grammar_errors[gbnf]) from None
            _bounded_put(self._grammars, gbnf, compiled, self.grammar_entries)
        else:
            self._grammars.move_to_end(gbnf)
        return compiled

    def _prepare_prefix(self, prefix: str) -> tuple[str, int]:
        """Make the engine's live state start with ``prefix``: how, and tokens evaluated."""
        if not prefix:
            return "none", 0
        saved = self.cache.get(prefix)
        tokens = saved.tokens if saved is not None else tuple(self.engine.tokenize_prompt(prefix))
        live = self.engine.live_tokens()
        if len(live) >= len(tokens) and tuple(live[: len(tokens)]) == tokens:
            return "live", 0
        if saved is not None:
            self.engine.load_prefix_state(saved.state, saved.tokens)
            return "restored", 0
        evaluated = self.engine.evaluate_prefix(tokens)
        if len(tokens) >= self.min_prefix_tokens:
            state, nbytes = self.engine.save_prefix_state()
            self.cache.put(prefix, tokens, state, nbytes)
        return "miss", evaluated

    def _serve(self, ticket: Ticket) -> Result:
        req = ticket.request
        start = self.clock()
        queued = start - ticket.received
        if ticket.cancelled or start >= ticket.deadline:
            why = "cancelled by the caller" if ticket.cancelled else (
                f"deadline passed after {queued:.2f} s in the queue")
            return Result(TIMEOUT, error=why, queue_seconds=queued)
        with self._cond:
            remembered = self._answer_from_memo(ticket, queued)
        if remembered is not None:
            return remembered
        try:
            grammar = self._grammar(req.grammar) if req.grammar else None
        except ValueError as exc:
            return Result(ERROR, error=f"invalid grammar: {exc}", queue_seconds=queued)
        how, prefix_evaluated = self._prepare_prefix(req.prefix)
        self.prefix_counts[how] += 1
        prepared = self.clock()

        turn_ends = (prepared + self.max_turn_seconds if self.max_turn_seconds is not None
                     else math.inf)
        preempted = False

        def should_stop() -> bool:
            nonlocal preempted
            now = self.clock()
            if ticket.cancelled or now >= ticket.deadline:
                return True
            if now >= turn_ends:
                with self._cond:
                    preempted = self._queue.others_waiting(req.client_id)
                return preempted
            return False

        out = self.engine.complete(req.prefix + req.suffix, grammar=grammar,
                                   max_tokens=req.max_tokens, stop=req.stop,
                                   temperature=req.temperature, seed=req.seed,
                                   should_stop=should_stop)
        end = self.clock()
        self.served_tokens["prompt"] += out.prompt_tokens
        self.served_tokens["prompt_eval"] += out.prompt_eval_tokens + prefix_evaluated
        self.served_tokens["completion"] += out.completion_tokens
        status, error = OK, ""
        if preempted:
            status, error = TIMEOUT, (f"turn of {self.max_turn_seconds:g} s used up while "
                                      "other clients waited (generation cut)")
        elif out.stopped_by_deadline or end > ticket.deadline:
            status, error = TIMEOUT, f"deadline passed during generation ({end - start:.2f} s)"
        result = Result(status, text=out.text if status == OK else "", error=error,
                        prompt_tokens=out.prompt_tokens,
                        prompt_eval_tokens=out.prompt_eval_tokens + prefix_evaluated,
                        completion_tokens=out.completion_tokens,
                        prefix_cache="" if how == "none" else how, queue_seconds=queued,
                        prefix_seconds=prepared - start, generate_seconds=end - prepared)
        with self._cond:
            self.memo.put(req, result)
        return result


def _bounded_put(items: OrderedDict, key: Any, value: Any, limit: int) -> None:
    items[key] = value
    items.move_to_end(key)
    while len(items) > limit:
        items.popitem(last=False)


class StandInEngine:
    """TEST ONLY: an ``Engine`` without a model (llm_node ``model_path:=test:stand-in`` under
    the test flag), each token ``step`` seconds, so queueing can be tested through the real
    node on any machine."""

    name = "stand-in"

    def __init__(self, step: float = 0.05) -> None:
        self.step = step
        self._live: list[int] = []

    def tokenize_prompt(self, text: str) -> list[int]:
        return [ord(c) % 256 for c in text]

    def live_tokens(self) -> Sequence[int]:
        return self._live

    def evaluate_prefix(self, tokens: Sequence[int]) -> int:
        self._live = list(tokens)
        return len(self._live)

    def save_prefix_state(self) -> tuple[Any, int]:
        return list(self._live), len(self._live)

    def load_prefix_state(self, state: Any, tokens: Sequence[int]) -> None:
        self._live = list(state)

    def compile_grammar(self, gbnf: str) -> Any:
        return gbnf

    def complete(self, prompt: str, *, grammar: Any, max_tokens: int, stop: Sequence[str],
                 temperature: float, seed: int | None,
                 should_stop: Callable[[], bool]) -> Completion:
        tokens = self.tokenize_prompt(prompt)
        done = 0
        while done < max_tokens and not should_stop():
            time.sleep(self.step)
            done += 1
        self._live = tokens
        return Completion(" yes" * done, len(tokens), len(tokens), done, done < max_tokens)


def _summary(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    ordered = sorted(values)
    p95 = ordered[min(len(ordered) - 1, int(round(0.95 * (len(ordered) - 1))))]
    return {"n": len(ordered), "mean": round(statistics.fmean(ordered), 4),
            "median": round(statistics.median(ordered), 4), "p95": round(p95, 4),
            "max": round(ordered[-1], 4)}
