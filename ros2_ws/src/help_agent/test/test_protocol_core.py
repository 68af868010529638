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


# ------------------------------------------------------------------ lifecycle and bounds


def _committed_session(**cfg) -> RequesterSession:
    config = SessionConfig(bidding_window=1.0, step_period=0.5, commit_margin=2.0, **cfg)
    s = RequesterSession("r1", "picker", X_C, now=0.0, config=config,
                         expected_helpers=["f1", "f2"])
    s.on_offer(offer("f1", 4, 1), 0.1)
    s.on_offer(offer("f2", 6, 2), 0.2)           # window closes early: f1 awarded (seq 0)
    s.on_ack("f1", AckResult.COMMITTED, 0, "", 0.3)
    assert s.phase is Phase.COMMITTED
    return s


def test_resend_interval_is_capped_by_max_ack_wait():
    s = RequesterSession("r1", "picker", X_C, now=0.0, expected_helpers=["f1"],
                         config=SessionConfig(bidding_window=1.0, ack_timeout=1.0, backoff=10.0,
                                              max_ack_wait=2.0, max_resends=5))
    s.on_offer(offer("f1"), 0.0)
    waits, now = [], 0.0
    for _ in range(4):
        nxt = s.next_deadline()
        waits.append(nxt - now)
        now = nxt
        assert confirmations(s.tick(now))[0].decision is Decision.ACCEPT
    assert waits == [1.0, 2.0, 2.0, 2.0]         # 1, then 10 and 100 capped at 2


def test_commitment_deadline_reauctions_without_the_silent_helper():
    s = _committed_session()
    assert s.next_deadline() == pytest.approx(0.3 + 4 * 0.5 + 2.0)
    assert s.tick(4.0) == []
    s.on_progress("f1", 4.0)                      # seen moving: the deadline moves on
    assert s.next_deadline() == pytest.approx(4.0 + 4.0)
    actions = s.tick(8.0)
    assert events(actions, "commitment_timeout")
    assert [(c.helper_id, c.decision) for c in confirmations(actions)] == [("f1", Decision.CANCEL)]
    assert Rebroadcast(1) in actions and s.attempt == 1 and s.phase is Phase.COLLECTING
    assert "f1" in s.excluded
    s.on_offer(Offer("f1", True, 1, 1, request_id="r1", attempt=1), 8.1)
    s.on_offer(Offer("f2", True, 6, 2, request_id="r1", attempt=1), 8.2)
    awarded = confirmations(s.tick(20.0))
    assert [(c.helper_id, c.decision) for c in awarded] == [("f2", Decision.ACCEPT)]


def test_helper_lost_after_commit_reauctions_and_is_eligible_once_seen_again():
    s = _committed_session()
    actions = s.helper_lost("f1", 1.0)
    assert events(actions, "helper_lost")[0].data["committed"] is True
    assert Rebroadcast(1) in actions and s.excluded == {"f1"}
    s.update_expected(["f2"], 1.5)                # the graph drops f1 ...
    assert s.excluded == {"f1"}
    s.update_expected(["f1", "f2"], 2.0)          # ... and f1 is back in the graph
    assert s.excluded == set()


def test_silent_helper_still_in_the_graph_stays_excluded_and_is_not_waited_for():
    s = _committed_session()
    s.update_expected(["f1", "f2"], 0.5)
    s.helper_lost("f1", 1.0)                      # silent, but DDS still lists it
    s.update_expected(["f1", "f2"], 1.5)
    s.update_expected(["f1", "f2"], 2.5)
    assert s.excluded == {"f1"}
    actions = s.on_offer(Offer("f2", True, 6, 2, request_id="r1", attempt=1), 1.6)
    assert events(actions, "window_closed")      # f2 was the only one to wait for
    assert [c.helper_id for c in confirmations(actions)] == ["f2"]


def test_failed_ack_is_closed_and_reauctions_completed_is_closed_every_time():
    s = _committed_session()
    actions = s.on_ack("f1", AckResult.FAILED, 0, "reset", 1.0)
    assert [(c.helper_id, c.decision) for c in confirmations(actions)] == [("f1", Decision.CLOSE)]
    assert events(actions, "helper_failed") and s.attempt == 1
    s2 = _committed_session()
    first = s2.on_ack("f1", AckResult.COMPLETED, 0, "", 1.0)
    assert s2.phase is Phase.COMPLETED and events(first, "completed")
    again = s2.on_ack("f1", AckResult.COMPLETED, 0, "", 1.5)     # the CLOSE was lost
    assert [c.decision for c in confirmations(again)] == [Decision.CLOSE]
    assert not events(again, "completed")


def test_reauctions_are_bounded():
    s = _committed_session(max_reauctions=1)
    s.helper_lost("f1", 1.0)
    s.on_offer(Offer("f2", True, 6, 2, request_id="r1", attempt=1), 1.1)
    s.tick(10.0)
    seq = [c for c in s.tick(10.0)]
    assert seq == [] and s.awardee == "f2"
    s.on_ack("f2", AckResult.COMMITTED, 1, "", 10.1)
    actions = s.helper_lost("f2", 11.0)
    assert s.phase is Phase.FAILED and events(actions, "no_feasible_offer")


def test_offer_for_an_older_attempt_is_ignored():
    s = _committed_session()
    s.helper_lost("f1", 1.0)
    late = s.on_offer(offer("f2"), 1.1)          # attempt 0, late
    assert events(late, "ignored") and "f2" not in s.offers


def test_ack_for_a_never_sent_sequence_is_ignored():
    s = _committed_session()
    assert events(s.on_ack("f1", AckResult.COMPLETED, 99, "", 1.0), "ignored")
    assert s.phase is Phase.COMMITTED


def test_negative_prices_never_win():
    ranked = rank_offers([offer("a", -50, 0), offer("b", 5, 5)], "optimal", X_C)
    assert [o.helper_id for o in ranked] == ["b"]


def test_sequence_window_rejects_a_forged_jump_and_keeps_genuine_ones():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    jump = h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 2**32 - 1)
    assert jump.kind is Reply.IGNORE and "window" in jump.reason
    assert h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0).kind is Reply.ADOPT


def test_accept_rechecks_availability():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    reply = h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0,
                              unavailable="blocked myself")
    assert reply.result is AckResult.REFUSED and "blocked" in reply.reason and not h.busy


def test_completed_job_is_never_readopted_and_completed_is_resent_until_close():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    h.commit("r1")
    done = h.complete(now=10.0)
    assert done.result is AckResult.COMPLETED and not h.busy
    late = h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 1)
    assert late.kind is Reply.ACK and late.result is AckResult.COMPLETED and not h.busy
    resend, _ = h.tick(10.0 + h.final_config.interval)
    assert [r.result for r in resend] == [AckResult.COMPLETED]
    h.on_confirmation("r1", "picker", "f1", Decision.CLOSE, 2)
    assert h.tick(1000.0) == ([], []) and h.unclosed == []


def test_unclosed_finals_are_given_up_after_max_sends():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    h.commit("r1")
    h.complete(now=0.0)
    sends, gave_up = 1, []
    for t in range(1, 200):
        due, gave_up = h.tick(float(t))
        sends += len(due)
        if gave_up:
            break
    assert sends == h.final_config.max_sends and gave_up[0].request_id == "r1"


def test_fail_and_requester_loss_release_the_commitment():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0)
    h.commit("r1")
    failed = h.fail("reset", now=0.0)
    assert failed.result is AckResult.FAILED and not h.busy and h.unclosed == ["r1"]
    h.record_answer("r2", "other", 0, True)
    h.on_confirmation("r2", "other", "f1", Decision.ACCEPT, 0)
    h.commit("r2")
    assert h.release_if_requester("somebody") is None and h.busy
    assert h.release_if_requester("other") == "r2" and not h.busy


def test_answer_memory_is_bounded_and_never_evicts_the_commitment():
    h = HelperState("f1", memory=5)
    h.record_answer("held", "picker", 0, True)
    h.on_confirmation("held", "picker", "f1", Decision.ACCEPT, 0)
    h.commit("held")
    for i in range(20):
        h.record_answer(f"r{i}", "picker", 0, False)
    assert len(h) == 5
    assert h.requester_of("held") == "picker"        # the committed answer survived
    assert h.is_new_request("r0", 0, "picker")       # an old one was evicted
    assert not h.is_new_request("r19", 0, "picker")


def test_release_all_forgets_every_answer():
    h = HelperState("f1")
    h.record_answer("r1", "picker", 0, True)
    h.release_all()
    assert len(h) == 0 and h.is_new_request("r1", 0, "picker")
    assert h.on_confirmation("r1", "picker", "f1", Decision.ACCEPT, 0).result is \
        AckResult.REFUSED
