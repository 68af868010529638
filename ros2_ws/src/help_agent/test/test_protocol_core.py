"""Unit tests of the help protocol core (no ROS, time injected)."""

from __future__ import annotations

import pytest

from help_agent.protocol import (
    AckResult,
    Decision,
    HelperState,
    Offer,
    Phase,
    Rebroadcast,
    Reply,
    RequesterSession,
    SendConfirmation,
    SessionConfig,
    SessionEvent,
    Strategy,
    parse_strategy,
    rank_offers,
    select_offer,
)

X_C = (7, 4)


def offer(helper: str, tau_help: int = 5, tau_new: int = 3, *, cell=(0, 0), can_help=True,
          request_id: str = "r1", distance: int | None = None, reason: str = "") -> Offer:
    return Offer(helper_id=helper, can_help=can_help, tau_help=tau_help, tau_new=tau_new,
                 helper_cell=cell, distance_to_conflict=distance, request_id=request_id,
                 decline_reason=reason)


def confirmations(actions) -> list[SendConfirmation]:
    return [a for a in actions if isinstance(a, SendConfirmation)]


def events(actions, kind: str) -> list[SessionEvent]:
    return [a for a in actions if isinstance(a, SessionEvent) and a.kind == kind]


def manhattan(a, b) -> int:
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


# ------------------------------------------------------------------ selection


def test_parse_strategy_rejects_unknown_names_readably():
    assert parse_strategy(" Optimal ") is Strategy.OPTIMAL
    with pytest.raises(ValueError, match="expected one of optimal, closest, first"):
        parse_strategy("cheapest")


def test_optimal_picks_least_sum_and_breaks_ties_by_robot_id():
    offers = [offer("f3", 4, 4), offer("f1", 2, 7), offer("f2", 5, 3), offer("p1", can_help=False)]
    assert select_offer(offers, "optimal", X_C).helper_id == "f2"   # 8 vs 9 vs 8 -> f2 < f3
    ranked = rank_offers(offers, Strategy.OPTIMAL, X_C)
    assert [o.helper_id for o in ranked] == ["f2", "f3", "f1"]


def test_closest_uses_the_distance_function_not_the_reported_distance():
    offers = [offer("a", cell=(7, 9), distance=1), offer("b", cell=(6, 4), distance=9),
              offer("c", cell=(8, 4), distance=9)]
    # the function wins over the reported distance; b and c tie at 1 -> b by id
    assert select_offer(offers, "closest", X_C, distance=manhattan).helper_id == "b"
    # without a function the reported distance decides
    assert select_offer(offers, "closest", X_C).helper_id == "a"


def test_closest_drops_helpers_that_cannot_reach_the_conflict():
    offers = [offer("a", cell=(0, 0)), offer("b", cell=(1, 1))]
    unreachable = {(0, 0): None, (1, 1): 12}
    assert [o.helper_id for o in rank_offers(offers, "closest", X_C,
                                              distance=lambda a, b: unreachable[a])] == ["b"]


def test_first_uses_arrival_then_time_then_id():
    offers = [Offer("b", True, received_at=2.0), Offer("a", True, received_at=2.0),
              Offer("c", True, received_at=1.0), Offer("d", False, received_at=0.0)]
    assert [o.helper_id for o in rank_offers(offers, "first", X_C)] == ["c", "a", "b"]


def test_select_offer_without_feasible_offer_is_none():
    assert select_offer([offer("a", can_help=False)], "optimal", X_C) is None
    assert select_offer([offer("a")], "optimal", X_C, exclude=["a"]) is None


# ------------------------------------------------------------------ requester session


def make_session(**config) -> RequesterSession:
    defaults = dict(bidding_window=2.0, ack_timeout=0.5, backoff=2.0, max_ack_wait=10.0,
                    max_resends=2)
    defaults.update(config)
    return RequesterSession("r1", "picker", X_C, now=0.0, config=SessionConfig(**defaults),
                            expected_helpers={"f1", "f2", "p2", "picker"},
                            distance=manhattan)


def test_window_closes_early_when_every_live_robot_answered():
    s = make_session()
    assert s.on_offer(offer("f1", 5, 5), 0.1)[0].kind == "offer"
    assert not confirmations(s.on_offer(offer("p2", can_help=False, reason="cannot lift"), 0.2))
    actions = s.on_offer(offer("f2", 2, 2), 0.3)
    assert events(actions, "window_closed")[0].data["waited"] == pytest.approx(0.3)
    [accept] = confirmations(actions)
    assert (accept.helper_id, accept.decision, accept.sequence) == ("f2", Decision.ACCEPT, 0)
    assert "2 + 2 = 4" in accept.reason and accept.strategy == "optimal"
    assert s.phase is Phase.AWARDING


def test_window_closes_at_deadline_with_a_silent_robot():
    s = make_session()
    s.on_offer(offer("f1", 5, 5), 0.1)
    assert s.tick(1.9) == []
    assert s.next_deadline() == pytest.approx(2.0)
    [accept] = confirmations(s.tick(2.0))
    assert accept.helper_id == "f1"


def test_commit_rejects_every_other_offerer_and_ignores_duplicates():
    s = make_session()
    s.on_offer(offer("f1", 5, 5), 0.1)
    s.on_offer(offer("p2", can_help=False), 0.1)
    s.on_offer(offer("f2", 1, 1), 0.2)
    actions = s.on_ack("f2", AckResult.COMMITTED, 0, "", 0.4, request_id="r1")
    assert s.phase is Phase.COMMITTED and s.winner == "f2"
    assert [(c.helper_id, c.decision) for c in confirmations(actions)] == [("f1", Decision.REJECT)]
    assert events(actions, "committed")[0].data["latency"] == pytest.approx(0.4)
    assert events(s.on_ack("f2", AckResult.COMMITTED, 1, "", 0.5), "ignored")
    assert s.tick(5.0) == []                           # nothing to re-send before the deadline


def test_stale_and_duplicate_offers_are_ignored():
    s = make_session()
    assert events(s.on_offer(offer("f1", request_id="old"), 0.1), "ignored")
    s.on_offer(offer("f1", 9, 9), 0.1)
    assert events(s.on_offer(offer("f1", 0, 0), 0.2), "ignored")      # first answer counts
    assert s.offers["f1"].cost == 18
    assert events(s.on_offer(offer("picker"), 0.2), "ignored")        # own offer
    assert events(s.on_ack("f1", AckResult.COMMITTED, 0, "", 0.3, request_id="old"), "ignored")


def test_accept_is_resent_with_backoff_then_next_best_gets_it():
    s = make_session()
    s.on_offer(offer("f1", 5, 5), 0.0)
    s.on_offer(offer("f2", 1, 1), 0.0)
    s.on_offer(offer("p2", can_help=False), 0.0)       # early close -> ACCEPT f2 seq 0 at t=0
    assert s.tick(0.49) == []
    [c1] = confirmations(s.tick(0.5))                   # 1st re-send after 0.5 s
    assert (c1.helper_id, c1.sequence) == ("f2", 1)
    assert s.tick(1.4) == []
    [c2] = confirmations(s.tick(1.5))                   # 2nd re-send after 1.0 s more
    assert c2.sequence == 2
    actions = s.tick(3.5)                               # 2.0 s more, max_resends reached
    assert events(actions, "helper_timeout")
    cancel, accept = confirmations(actions)
    assert (cancel.helper_id, cancel.decision, cancel.sequence) == ("f2", Decision.CANCEL, 3)
    assert (accept.helper_id, accept.decision, accept.sequence) == ("f1", Decision.ACCEPT, 0)
    # the slow helper wakes up and commits: it is told to stand down again
    [again] = confirmations(s.on_ack("f2", AckResult.COMMITTED, 2, "", 3.6))
    assert (again.helper_id, again.decision) == ("f2", Decision.CANCEL)
    s.on_ack("f1", AckResult.COMMITTED, 0, "", 3.7)
    assert s.winner == "f1"


def test_refused_award_moves_to_next_best():
    s = make_session()
    for o in (offer("f1", 5, 5), offer("f2", 1, 1), offer("p2", can_help=False)):
        s.on_offer(o, 0.0)
    actions = s.on_ack("f2", AckResult.REFUSED, 0, "already committed to r0", 0.1)
    assert events(actions, "refused")[0].data["reason"] == "already committed to r0"
    [accept] = confirmations(actions)
    assert accept.helper_id == "f1"
    assert events(s.on_ack("f2", AckResult.REFUSED, 1, "again", 0.2), "ignored")


def test_helper_lost_while_awarded_goes_to_next_best_at_once():
    s = make_session()
    for o in (offer("f1", 5, 5), offer("f2", 1, 1), offer("p2", can_help=False)):
        s.on_offer(o, 0.0)
    [accept] = confirmations(s.helper_lost("f2", 0.1))
    assert accept.helper_id == "f1"


def test_helper_lost_while_collecting_can_close_the_window():
    s = make_session()
    s.on_offer(offer("f1", 5, 5), 0.0)
    s.on_offer(offer("p2", can_help=False), 0.0)
    [accept] = confirmations(s.helper_lost("f2", 0.5))
    assert accept.helper_id == "f1"


def test_no_feasible_offer_reports_reasons_and_retries_with_next_attempt():
    s = make_session(max_attempts=2, retry_delay=1.0)
    s.on_offer(offer("p2", can_help=False, reason="cannot lift pallets"), 0.0)
    s.on_offer(offer("f1", can_help=False, reason="planner timeout"), 0.0)
    actions = s.tick(2.0)
    [report] = events(actions, "no_feasible_offer")
    assert "p2: cannot lift pallets" in report.text and "f1: planner timeout" in report.text
    assert "f2: no answer" in report.text and report.data["will_retry"]
    assert s.phase is Phase.RETRY_WAIT and s.next_deadline() == pytest.approx(3.0)
    retry = s.tick(3.0)
    assert Rebroadcast(1) in retry and s.attempt == 1 and s.phase is Phase.COLLECTING
    assert s.offers == {}
    # second round fails too: no more attempts
    s.tick(5.0)
    assert s.phase is Phase.FAILED and s.next_deadline() is None


def test_late_feasible_offer_rescues_a_failed_round():
    s = make_session(max_attempts=1)
    s.on_offer(offer("p2", can_help=False), 0.0)
    s.tick(2.0)
    assert s.phase is Phase.FAILED
    [accept] = confirmations(s.on_offer(offer("f1", 3, 3), 2.5))
    assert accept.helper_id == "f1" and s.phase is Phase.AWARDING


def test_late_offer_after_commit_is_rejected():
    s = make_session()
    for o in (offer("f1", 5, 5), offer("f2", 1, 1), offer("p2", can_help=False)):
        s.on_offer(o, 0.0)
    s.on_ack("f1", AckResult.COMMITTED, 0, "", 0.1)    # not the awardee: stale
    assert s.phase is Phase.AWARDING
    s.on_ack("f2", AckResult.COMMITTED, 0, "", 0.1)
    s2 = make_session()
    s2.expected = {"f1"}
    s2.on_offer(offer("f1"), 0.0)
    s2.on_ack("f1", AckResult.COMMITTED, 0, "", 0.1)
    [reject] = confirmations(s2.on_offer(offer("f9"), 0.2))
    assert (reject.helper_id, reject.decision) == ("f9", Decision.REJECT)


def test_completed_even_if_committed_ack_was_lost():
    s = make_session()
    for o in (offer("f1", 5, 5), offer("f2", 1, 1), offer("p2", can_help=False)):
        s.on_offer(o, 0.0)
    assert events(s.on_ack("f2", AckResult.COMPLETED, 0, "", 5.0), "completed")
    assert s.phase is Phase.COMPLETED and s.winner == "f2" and not s.active


def test_cancel_frees_the_committed_helper():
    s = make_session()
    for o in (offer("f1", 5, 5), offer("f2", 1, 1), offer("p2", can_help=False)):
        s.on_offer(o, 0.0)
    s.on_ack("f2", AckResult.COMMITTED, 0, "", 0.1)
    [cancel] = confirmations(s.cancel("reset"))
    assert (cancel.helper_id, cancel.decision, cancel.sequence) == ("f2", Decision.CANCEL, 1)
    assert s.phase is Phase.CANCELLED


def test_closest_and_first_sessions():
    s = make_session(strategy="closest")
    s.on_offer(offer("f1", 1, 1, cell=(7, 6)), 0.0)     # 2 steps
    s.on_offer(offer("f2", 9, 9, cell=(7, 5)), 0.1)     # 1 step
    [accept] = confirmations(s.on_offer(offer("p2", can_help=False), 0.2))
    assert accept.helper_id == "f2" and "1 steps" in accept.reason
    s = make_session(strategy="first")
    s.on_offer(offer("f2", 9, 9), 0.0)
    s.on_offer(offer("f1", 1, 1), 0.0)
    [accept] = confirmations(s.on_offer(offer("p2", can_help=False), 0.1))
    assert accept.helper_id == "f2"


def test_session_config_validates():
    with pytest.raises(ValueError, match="bidding_window"):
        SessionConfig(bidding_window=0)
    with pytest.raises(ValueError, match="strategy"):
        SessionConfig(strategy="nope")


# ------------------------------------------------------------------ helper side


def test_helper_ignores_own_and_duplicate_requests_but_answers_retries():
    h = HelperState("f1")
    assert not h.is_new_request("r1", 0, "f1")
    assert h.is_new_request("r1", 0, "picker")
    h.reserve("r1", "picker", 0)
    assert not h.is_new_request("r1", 0, "picker")
    assert h.is_new_request("r1", 1, "picker")


def test_helper_commits_once_and_refuses_a_second_accept():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True, payload="plan1")
    h.record_answer("r2", "picker2", 0, True, payload="plan2")
    adopt = h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    assert adopt.kind is Reply.ADOPT and h.busy
    # a re-send while adopting is swallowed, then answered by commit with its sequence
    assert h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 1).kind is Reply.IGNORE
    committed = h.commit("r1")
    assert (committed.result, committed.sequence, committed.requester_id) == (
        AckResult.COMMITTED, 1, "picker")
    second = h.on_confirmation("r2", "picker2", "f1", Decision.ACCEPT, 0)
    assert second.result is AckResult.REFUSED and "already committed to r1" in second.reason
    # a lost ack: the requester re-sends, the helper re-acks COMMITTED without re-adopting
    again = h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 2)
    assert (again.kind, again.result, again.sequence) == (Reply.ACK, AckResult.COMMITTED, 2)
    # the same sequence again (a DDS duplicate) or an older one is ignored
    assert h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 2).kind is Reply.IGNORE
    assert h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 1).kind is Reply.IGNORE
    done = h.complete()
    assert done.result is AckResult.COMPLETED and not h.busy


def test_helper_refuses_accept_for_declined_or_unknown_requests():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, False)
    assert h.on_confirmation("r1", "picker", "f1", 1, 0).result is AckResult.REFUSED
    assert "no offer" in h.on_confirmation("zz", "picker", "f1", 1, 0).reason
    assert h.on_confirmation("r1", "picker", "f2", 1, 1).kind is Reply.IGNORE   # misrouted
    assert h.on_confirmation("r1", "other", "f1", 1, 1).kind is Reply.IGNORE    # wrong requester


def test_cancel_releases_the_commitment_and_reject_makes_later_accepts_stale():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    h.commit("r1")
    cancel = h.on_confirmation("r1", "picker", "f1", Decision.CANCEL, 1)
    assert cancel.result is AckResult.RELEASED and cancel.released_commitment and not h.busy
    h.record_answer("r2", "p2", 0, True)
    assert h.on_confirmation("r2", "p2", "f1", Decision.REJECT, 0).result is AckResult.RELEASED
    assert h.on_confirmation("r2", "p2", "f1", Decision.ACCEPT, 1).result is AckResult.REFUSED


def test_refuse_after_failed_adoption_frees_the_robot():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    refused = h.refuse("r1", "re-plan infeasible")
    assert refused.result is AckResult.REFUSED and refused.reason == "re-plan infeasible"
    assert not h.busy
    assert h.commit("r1").kind is Reply.IGNORE


def test_two_requesters_racing_for_one_helper_get_one_commit():
    """The requester side and helper side together: one helper, two sessions."""
    h = HelperState("f1")
    sessions = {rid: RequesterSession(rid, req, X_C, now=0.0, expected_helpers={"f1"})
                for rid, req in (("ra", "pa"), ("rb", "pb"))}
    for rid, s in sessions.items():
        h.record_answer(rid, s.requester_id, 0, True)
    commits = 0
    for rid, s in sessions.items():
        [accept] = confirmations(s.on_offer(offer("f1", request_id=rid), 0.0))
        reply = h.on_confirmation(rid, s.requester_id, "f1", accept.decision, accept.sequence)
        if reply.kind is Reply.ADOPT:
            reply = h.commit(rid)
        s.on_ack("f1", reply.result, reply.sequence, reply.reason, 0.1, request_id=rid)
        commits += reply.result is AckResult.COMMITTED
    assert commits == 1
    assert sessions["ra"].phase is Phase.COMMITTED
    assert sessions["rb"].phase is Phase.FAILED
