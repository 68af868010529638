"""A re-sent conflict the robot already handled is not dropped silently (issue #27).

On the plain core with the in-memory bus of ``test_robot_agent``: the duplicate is logged as
``conflict_duplicate``; while its round is open nothing else happens; once the round is over
(no helper could take it) and the robot is still blocked, a new round starts by itself.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from help_agent.robot_agent import DUPLICATE_LOG_S, DUPLICATE_RETRY_S


def _bus_module():
    """``test_robot_agent`` (its Bus), loaded by path: pytest imports tests with importlib."""
    name = "help_agent_test_robot_agent_bus"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, Path(__file__).with_name("test_robot_agent.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


Bus = _bus_module().Bus


def _requests(bus: Bus) -> list[str]:
    return [p.fields["request_id"] for s, p in bus.published
            if p.kind == "request" and s == "mobile_1"]


def test_a_duplicate_while_the_round_is_open_is_logged_once_per_interval():
    bus = Bus()
    bus.conflict()
    for _ in range(5):                              # the detector re-reports every frame
        bus.conflict()
    dup = bus.of("conflict_duplicate", "mobile_1")
    assert len(dup) == 1 and dup[0]["action"] == "none", dup
    assert dup[0]["why"] == "a request is open" and dup[0]["request_id"] == _requests(bus)[0]
    bus.now += DUPLICATE_LOG_S
    bus.conflict()
    assert len(bus.of("conflict_duplicate", "mobile_1")) == 2
    assert len(set(_requests(bus))) == 1


def test_a_conflict_that_outlived_its_failed_round_gets_a_new_round():
    bus = Bus()
    for helper in ("forklift_1", "forklift_2"):
        bus.kill(helper)                            # nobody can help: the round fails
    first = bus.conflict()
    bus.advance(12.0)
    assert bus.of("no_feasible_offer", "mobile_1"), bus.events[-5:]
    assert not any(r.session.active for r in bus.agents["mobile_1"].requests.values())
    bus.dead.clear()                                # the helpers are back
    bus.peers()
    bus.conflict()                                  # still blocked: the detector re-reports
    if bus.now < DUPLICATE_RETRY_S:
        assert len(set(_requests(bus))) == 1
        bus.advance(DUPLICATE_RETRY_S)
        bus.conflict()
    again = bus.of("conflict_duplicate", "mobile_1", action="new_round")
    assert len(again) == 1 and again[0]["request_id"] == first, bus.events[-5:]
    ids = list(dict.fromkeys(_requests(bus)))
    assert len(ids) == 2 and ids[0] == first        # a new round with a new request id
    assert bus.of("request_received", "forklift_1", request_id=ids[1])
