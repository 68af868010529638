"""Names: valid robot ids only; conversions round-trip."""

from __future__ import annotations

import pytest

from help_common import names


@pytest.mark.parametrize("rid", ["forklift_1", "mobile_1", "a", "R2d2", "x" * 64])
def test_valid_robot_ids(rid):
    assert names.is_valid_robot_id(rid)
    assert names.robot_topic(rid, names.OFFERS) == f"/{rid}/help/offers"


@pytest.mark.parametrize("rid", ["", "x/y", "1abc", "a b", "a__b", "_a", "x" * 65, None, 3,
                                 "ä", "a-b", "../etc"])
def test_invalid_robot_ids(rid):
    assert not names.is_valid_robot_id(rid)
    if isinstance(rid, str):
        with pytest.raises(ValueError):
            names.robot_topic(rid, names.OFFERS)


def test_service_names_are_consistent():
    assert names.PLANNER_SERVICE == f"/{names.PLANNER_NAMESPACE}/{names.PLANNER_SERVICE_RELATIVE}"
    assert names.SIM_RESET.endswith(names.SIM_RESET_SERVICE[1:])


def test_conversions_round_trip():
    pytest.importorskip("help_msgs.msg")
    from help_common import convert
    from help_msgs.msg import HelpOffer

    assert convert.cell_from_msg(convert.cell_to_msg((3, 4))) == (3, 4)
    regions = {"b": [(1, 2)], "a": [(0, 0), (0, 1)]}
    msgs = convert.regions_to_msgs(regions)
    assert [m.name for m in msgs] == ["a", "b"]
    assert convert.regions_from_msgs(msgs) == regions
    offer = HelpOffer(request_id="q", helper_id="f", can_help=True, tau_help=3, tau_new=2,
                      attempt=1, solve_seconds=0.5, distance_to_conflict=4)
    offer.helper_cell = convert.cell_to_msg((5, 6))
    plain = convert.offer_from_msg(offer)
    assert (plain.cost, plain.attempt, plain.helper_cell, plain.solve_seconds) == (5, 1, (5, 6),
                                                                                   0.5)
    assert convert.offer_from_record(convert.offer_record(offer, 2)) == plain.__class__(
        helper_id="f", can_help=True, tau_help=3, tau_new=2, helper_cell=(5, 6),
        distance_to_conflict=4, arrival=2, attempt=1, solve_seconds=0.5)
