"""The simulator's robot admission (issue #27): forged states cannot grow its world or maps."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from help_common import validation
from warehouse_sim.robot_intake import RobotIntake, bounds_of
from warehouse_sim.scenario import load_gridmap

KNOWN = {"mobile_1", "forklift_1"}


def cell(x: int, y: int) -> SimpleNamespace:
    return SimpleNamespace(x=x, y=y)


def state(robot_id: str = "", x: int = 1, y: int = 1, **changes) -> SimpleNamespace:
    fields = dict(robot_id=robot_id, robot_type="forklift", capabilities="", cell=cell(x, y),
                  status="idle", current_request_id="", task_specs=[], plan=[cell(x, y)],
                  plan_step=0, pick_steps=[], place_steps=[], plan_revision=1)
    fields.update(changes)
    return SimpleNamespace(**fields)


@pytest.fixture
def intake() -> RobotIntake:
    return RobotIntake(bounds_of(load_gridmap(None)), max_extra=3, forget_after=60.0,
                       max_rejected=16)


def test_known_robots_are_admitted_and_bad_states_refused_in_every_mode(intake):
    assert intake.check("mobile_1", state(), known=KNOWN, present=KNOWN) == ""
    assert intake.check("mobile_1", state("mobile_1"), known=KNOWN, present=KNOWN) == ""
    assert "state topic of mobile_1" in intake.check("mobile_1", state("forklift_1"),
                                                     known=KNOWN, present=KNOWN)
    assert "off the" in intake.check("mobile_1", state(x=500), known=KNOWN, present=KNOWN)
    assert "status" in intake.check("mobile_1", state(status="dancing"), known=KNOWN,
                                    present=KNOWN)
    long_plan = [cell(1, 1)] * 100_000
    assert "plan" in intake.check("mobile_1", state(plan=long_plan), known=KNOWN,
                                  present=KNOWN)
    assert intake.check("a/b", state(), known=KNOWN, present=KNOWN) != ""


def test_extra_robots_are_bounded(intake):
    present = set(KNOWN)
    for i in range(20):                               # a flood of forged ghost robots
        rid = f"ghost_{i}"
        if not intake.check(rid, state(), known=KNOWN, present=present):
            present.add(rid)
    assert len(present - KNOWN) == 3
    # a present extra robot keeps being admitted, and a known one always is
    assert intake.check("ghost_0", state(), known=KNOWN, present=present) == ""
    assert intake.check("mobile_1", state(), known=KNOWN, present=present) == ""
    assert "limit 3" in intake.check("ghost_19", state(), known=KNOWN, present=present)


def test_silent_extra_robots_are_forgotten_known_ones_never(intake):
    present = set(KNOWN) | {"ghost_1", "ghost_2"}
    for rid in present:
        intake.heard(rid, 0.0)
    intake.heard("ghost_2", 50.0)
    assert intake.forget(30.0, known=KNOWN, present=present) == []
    assert intake.forget(61.0, known=KNOWN, present=present) == ["ghost_1"]
    present.discard("ghost_1")
    assert intake.forget(200.0, known=KNOWN, present=present) == ["ghost_2"]
    present.discard("ghost_2")
    assert intake.forget(10_000.0, known=KNOWN, present=present) == []
    assert set(intake._heard) <= KNOWN                # noqa: SLF001 - nothing else kept


def test_rejected_revisions_are_logged_once_and_bounded(intake):
    assert intake.first_rejection("mobile_1", 7)
    assert not intake.first_rejection("mobile_1", 7)
    for revision in range(10_000):                    # forged revisions without end
        intake.first_rejection("mobile_1", revision)
    assert intake.rejected == 16


def test_subscriptions_to_discovered_robots_are_bounded(intake):
    subscribed = set(KNOWN) | {f"ghost_{i}" for i in range(6)}
    assert intake.may_subscribe("mobile_1", subscribed, KNOWN)
    assert not intake.may_subscribe("ghost_99", subscribed, KNOWN)
    assert intake.may_subscribe("ghost_99", KNOWN, KNOWN)


def test_drops_are_counted_and_reported_once_a_minute(intake):
    reports = [intake.drop("ghost_1", "status bad", float(t)) for t in range(100)]
    assert reports[0] == 1 and reports[60] == 60
    assert sum(r is not None for r in reports) == 2
    assert intake.drops.total == 100
    assert isinstance(intake.bounds, validation.Bounds)
