"""The robot's planner calls in flight, as plain bookkeeping (no rclpy).

The agent asks for a plan with ``CallPlanner(token, ...)``; the node builds the request, and
this table tracks the call until the agent can be told the outcome, on the node's steady
clock::

    add(token, request, ...)     a new call; unsent while the planner service is undiscovered
    sent(token, handle, now)     the node did ``client.call_async``: the deadline starts
    answered(token, epoch, ...)  a response (or a failure) came back
    due(now, ready) / check()    the tick: unsent calls to start now, calls past their wait for
                                 an undiscovered service or past their deadline
    forget()                     a reset: every call is dropped, late responses are ignored

A call ends exactly once: the first of its answer, its timeout or its give-up is reported
(``Finished``: the ``planned`` event and what to pass to ``RobotAgent.on_planner``); whatever
comes later for the same token (a late response after a timeout, a response after a reset) is
ignored. The node keeps only ``client.call_async`` / ``remove_pending_request``.

Answers are authenticated (issue #27, ``check_answer``): the node signs each request as the
robot when it sends it; in auth mode enforce an answer that is unsigned, signed by anyone but
``planner`` or bound to another request (its ``client_id`` / ``request_counter`` /
``request_epoch`` echoes) is an error, "planner answer not authentic: ...", and its plan is
never adopted; in warn mode it is counted and logged, and used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from help_agent.robot_agent import PlanOutcome
from help_common import auth

#: An answer of the planner service ``S`` is signed over the topic ``S + RESPONSE_SUFFIX``.
RESPONSE_SUFFIX = "/response"
NOT_AUTHENTIC = "planner answer not authentic"


def check_answer(response: Any, request: Any, service: str, client_id: str,
                 verifier: auth.Verifier) -> auth.Verdict:
    """Is ``response`` the planner's answer to this robot's signed ``request`` sent to the
    resolved ``service``? A failed verdict names the reason (never raises)."""
    try:
        verdict = verifier.verify(response, service + RESPONSE_SUFFIX, auth.PLANNER_ID)
        if not verdict.ok:
            return verdict
        echoes = (("client_id", str(response.client_id), client_id),
                  ("request_counter", int(response.request_counter), int(request.auth.counter)),
                  ("request_epoch", int(response.request_epoch),
                   int(getattr(request.auth, "epoch", 0))))
    except Exception as exc:  # noqa: BLE001 - a malformed answer must not kill the robot
        return auth.Verdict(False, "malformed", detail=str(exc)[:200])
    for name, got, want in echoes:
        if got != want:
            return auth.Verdict(False, "not_this_request", verdict.signer,
                                f"{name} {str(got)[:64]!r}, this request's is {str(want)[:64]!r}")
    return verdict


def answer_problem(verdict: auth.Verdict) -> str:
    """The error a robot reports for a failed ``check_answer``."""
    detail = f" ({verdict.detail})" if verdict.detail else ""
    return f"{NOT_AUTHENTIC}: {verdict.reason}{detail}"


@dataclass
class PendingCall:
    """One planner call: ``handle`` is the client's future once sent (None = not yet)."""

    token: int
    request: Any
    what: str
    added: float              # when the agent asked (the ``seconds`` of the planned event)
    wait_until: float         # give up if the service is still undiscovered then
    deadline: float = math.inf
    timeout: float = 0.0      # the planner timeout the deadline was set with
    handle: Any = None


@dataclass(frozen=True)
class Finished:
    """A call that ended: report it with ``event()``, then ``RobotAgent.on_planner``.

    ``handle`` is set when a sent request timed out: the node withdraws it from its client
    (``remove_pending_request``) so that a late answer does not pile up there."""

    token: int
    what: str
    outcome: PlanOutcome | None
    error: str
    seconds: float
    handle: Any = None

    def event(self) -> dict[str, Any]:
        """The fields of the ``planned`` event."""
        outcome = self.outcome
        return {"what": self.what, "status": outcome.status if outcome else "none",
                "error": self.error or (outcome.message if outcome else ""),
                "seconds": round(self.seconds, 3),
                "solve_seconds": outcome.solve_seconds if outcome else None}


class PlannerCalls:
    """Token -> pending call, with the per-call deadline and the give-up rules."""

    def __init__(self, service: str, timeout: float) -> None:
        self.service = service
        self.timeout = float(timeout)      # for calls sent from now on (a parameter)
        self.epoch = 0
        self._calls: dict[int, PendingCall] = {}

    def __len__(self) -> int:
        return len(self._calls)

    def __contains__(self, token: int) -> bool:
        return token in self._calls

    def add(self, token: int, request: Any, *, what: str, wait: float,
            now: float) -> PendingCall:
        """A new call: it waits up to ``wait`` s (``math.inf``: for ever) for the service."""
        call = PendingCall(token, request, what, now, now + wait)
        self._calls[token] = call
        return call

    def sent(self, token: int, handle: Any, now: float) -> int:
        """The request of ``token`` went out at ``now``: its deadline is ``now + timeout``.

        Returns the epoch to hand back with the answer (``answered``)."""
        call = self._calls[token]
        call.timeout = self.timeout
        call.deadline = now + self.timeout
        call.handle = handle
        return self.epoch

    def answered(self, token: int, epoch: int, outcome: PlanOutcome | None, error: str,
                 now: float) -> Finished | None:
        """The answer of a call sent in ``epoch``; None when it is stale (timed out, reset)."""
        if epoch != self.epoch:
            return None
        call = self._calls.pop(token, None)
        if call is None:
            return None
        return Finished(token, call.what, outcome, error, now - call.added)

    def due(self, now: float, ready: bool) -> list[int]:
        """Tokens the tick must ``check`` now, oldest first."""
        return [t for t, c in self._calls.items()
                if (c.handle is None and (ready or now >= c.wait_until))
                or (c.handle is not None and now >= c.deadline)]

    def check(self, token: int, now: float, ready: bool) -> PendingCall | Finished | None:
        """What to do about ``token`` now: the ``PendingCall`` to send (the service is ready),
        a ``Finished`` give-up or timeout (the call is gone), or None (nothing, or no such
        call any more: an earlier one's outcome may have reset the robot)."""
        call = self._calls.get(token)
        if call is None:
            return None
        if call.handle is None:
            if ready:
                return call
            if now < call.wait_until:
                return None
            error = f"planner service {self.service} is not available"
        elif now >= call.deadline:
            error = f"planner did not answer within {call.timeout} s"
        else:
            return None
        del self._calls[token]
        return Finished(token, call.what, None, error, now - call.added, call.handle)

    def forget(self) -> list[Any]:
        """Drop every call (a reset); returns the handles of sent ones, to withdraw."""
        self.epoch += 1
        handles = [c.handle for c in self._calls.values() if c.handle is not None]
        self._calls.clear()
        return handles
