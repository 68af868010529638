"""One capability parser: a truth table of phrasings, and simulator and agent agree on it."""

from __future__ import annotations

import pytest

from help_common.capabilities import (
    can_lift,
    default_capabilities,
    has_ability,
    parse_capabilities,
)

#: phrasing -> may the robot lift pallets?
LIFT_TABLE = {
    "can navigate; can lift pallets": True,
    "can navigate; cannot lift pallets": False,
    "unable to lift pallets": False,
    "Unable to lift pallets, can navigate": False,
    "can't lift pallets": False,
    "can\u2019t lift anything heavy": False,
    "can not lift": False,
    "not able to lift pallets": False,
    "is not able to raise loads": False,
    "incapable of lifting": False,
    "never lifts pallets": False,
    "does not lift pallets": False,
    "doesn't lift": False,
    "no lifting": False,
    "without a lift": False,
    "lifts pallets up to 1 t": True,
    "forklift": True,
    "can pick up pallets and navigate": True,
    "can navigate but cannot lift pallets": False,
    "can navigate": False,          # not mentioned: unknown means no
    "": False,
    "can hoist and carry loads": True,
}


@pytest.mark.parametrize(("text", "expected"), sorted(LIFT_TABLE.items()))
def test_lift_truth_table(text, expected):
    assert can_lift(text) is expected


@pytest.mark.parametrize(("text", "expected"), sorted(LIFT_TABLE.items()))
def test_simulator_and_agent_agree(text, expected):
    from help_agent.reasoning import HelpSite, RequestInfo, RobotProfile, TemplateReasoner
    from warehouse_sim.world import World

    class _Grid:
        width, height, regions = 3, 1, {}

        def is_free(self, cell):
            return True

        def free_cells(self):
            return [(0, 0), (1, 0), (2, 0)]

    world = World(_Grid())
    world.add_robot("r", (0, 0), robot_type="mobile_picker", capabilities=text)
    sim_says = world.robots["r"].can_lift
    SITE = HelpSite("help_site", (1, 0), "drop_site", (2, 0), "pnp(help_site, drop_site)")
    request = RequestInfo("q-1", "p", "a pallet blocks the aisle", "pallet in the aisle",
                          (1, 0), ("lift pallets",))
    answer = TemplateReasoner().can_help(request, RobotProfile("r", "forklift", text, (0, 0)),
                                         distance=1, site=SITE)
    agent_says = answer.can_help
    assert sim_says is expected
    assert agent_says is expected


def test_clauses_and_other_abilities():
    assert parse_capabilities("can navigate; cannot lift pallets") == {
        "navigate": True, "lift": False}
    assert parse_capabilities("drives and pushes objects but cannot carry") == {
        "navigate": True, "push": True, "carry": False}
    assert has_ability("can move", "navigate")
    assert not has_ability("can move", "push")


def test_default_capabilities_by_type():
    assert can_lift(default_capabilities("forklift"))
    assert not can_lift(default_capabilities("mobile_picker"))
    assert not can_lift(default_capabilities("unknown_type"))
