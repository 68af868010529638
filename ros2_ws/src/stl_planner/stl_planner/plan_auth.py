"""Signed PlanPath calls, the planner's side (plain Python, no rclpy).

Issue #27: the planner's answers were not signed, so a second server under
``/planner/plan_path`` could hand robots bad plans, and anyone could ask in a robot's name.

* A robot fills ``client_id`` with its id and signs the request over the topic = the resolved
  service name (``help_common.auth.canonical_bytes``).
* The planner (``authenticate``): in auth mode enforce a request whose signature does not
  verify, or whose signer is not its ``client_id``, is refused (status ``error`` with the
  reason, no solve); in warn mode it is logged and served; off checks nothing. The admission
  key of a request (``solver_pool``) is its ``client_id``, in enforce mode its verified signer.
* The planner signs every answer as ``planner`` over ``<service>/response`` after it echoed
  the request's ``client_id``, ``auth.counter`` and ``auth.epoch`` (``bind_response``), so an
  answer cannot be replayed to another robot or to another request of the same robot.

The robot's check of an answer is ``help_agent.planner_calls.check_answer``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from help_common import auth

RESPONSE_SUFFIX = "/response"


def response_topic(service: str) -> str:
    """The topic an answer of ``service`` is signed over (requests: ``service`` itself)."""
    return f"{service}{RESPONSE_SUFFIX}"


@dataclass(frozen=True)
class RequestCheck:
    """Outcome of ``authenticate``: ``refuse`` is the reason to refuse ('' = serve it),
    ``verdict`` the failed signature check to count and log (None when it verified or auth
    is off), ``client`` the admission key."""

    client: str
    refuse: str = ""
    verdict: auth.Verdict | None = None


def authenticate(req: Any, service: str, mode: str,
                 verifier: auth.Verifier | None) -> RequestCheck:
    """Check a PlanPath request as received on ``service`` (never raises)."""
    client = str(getattr(req, "client_id", "") or "")
    if mode == "off" or verifier is None:
        return RequestCheck(client)
    try:
        if not client:
            verdict = auth.Verdict(False, "wrong_signer", str(req.auth.signer_id),
                                   "the request names no client_id")
        else:
            verdict = verifier.verify(req, service, client)
    except Exception as exc:  # noqa: BLE001 - a malformed request must not kill the planner
        verdict = auth.Verdict(False, "malformed", detail=str(exc)[:200])
    if verdict.ok:
        return RequestCheck(verdict.signer)
    if mode != "enforce":
        return RequestCheck(client, "", verdict)
    detail = f" ({verdict.detail})" if verdict.detail else ""
    return RequestCheck(client, f"request not authentic: {verdict.reason}{detail}", verdict)


def bind_response(resp: Any, req: Any, signer: auth.Signer | None, service: str) -> Any:
    """Echo the request's client id, counter and epoch into ``resp`` and sign it as the
    planner over ``response_topic(service)`` (unsigned when ``signer`` is None)."""
    resp.client_id = str(req.client_id)
    resp.request_counter = int(req.auth.counter)
    resp.request_epoch = int(getattr(req.auth, "epoch", 0))
    if signer is not None:
        signer.sign(resp, response_topic(service))
    return resp


class RefusalLog:
    """Rate-limits the planner's log lines about refused requests: one line per client and
    reason kind per ``every_s`` with the count since the last one (a flood of refused
    requests must not flood the log). Bounded in the number of keys it remembers."""

    def __init__(self, every_s: float = 30.0, max_keys: int = 256) -> None:
        self.every_s = float(every_s)
        self.max_keys = int(max_keys)
        self._last: dict[tuple[str, str], tuple[float, int]] = {}
        self._lock = threading.Lock()

    def due(self, client: str, kind: str, now: float) -> int:
        """How many refusals to report now (this one included); 0 = stay quiet."""
        with self._lock:
            return self._due((client[:64], kind[:40]), now)

    def _due(self, key: tuple[str, str], now: float) -> int:
        last = self._last.get(key)
        if last is not None and now - last[0] < self.every_s:
            self._last[key] = (last[0], last[1] + 1)
            return 0
        if last is None and len(self._last) >= self.max_keys:
            self._last.clear()
        self._last[key] = (now, 0)
        return 1 + (last[1] if last else 0)
