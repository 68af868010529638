"""Honest trial records (issue #27), on the plain parts of the trial runner: a trial in which a
robot did not answer is invalid and left out of every figure, the summary counts and lists the
failed ones, a dead fleet process is started again (not for a configuration error, not for
ever), and an unreadable bag of a killed run is removed at the next start."""

from __future__ import annotations

import sys
import time

import pytest

from help_common.convert import offer_from_record
from stl_planner.gridmap import GridMap, default_map_path
from warehouse_bringup.fleet import ProcessSpec
from warehouse_experiments.exp2 import core as exp2
from warehouse_experiments.exp2 import summarize
from warehouse_experiments.exp2.trial_runner import (
    FleetDown,
    FleetProcesses,
    remove_incomplete_bags,
    write_summary,
)

GRID = GridMap.load(default_map_path())


def _record(seed: int, answered: int = 6) -> dict:
    """A record as the runner writes it: the nearest ``answered`` forklifts offer."""
    spec = exp2.generate_trial(GRID, seed, horizon=80)
    offers = []
    for i, helper in enumerate(spec.helpers[:answered]):
        offers.append({"helper": helper.robot_id, "can_help": True, "tau_help": 5 + i,
                       "tau_new": 1, "helper_cell": list(helper.start), "arrival": i,
                       "solve_seconds": 0.1 + i, "decline_reason": "",
                       "distance_to_conflict": 3, "plan": [], "help_regions": {}})
    outcomes = exp2.evaluate_strategies(
        [offer_from_record(o) for o in offers], spec.help_site, GRID)
    return {"trial": f"trial_{seed:06d}", "seed": seed, "spec": spec.to_dict(),
            "offers": offers, "awarded": offers[0]["helper"] if offers else None,
            "strategies": {k: vars(v) for k, v in outcomes.items()}, "cleared": True}


def test_a_record_missing_an_answer_is_invalid_and_left_out_of_the_figures():
    full, short = _record(1), _record(2, answered=5)
    missing = short["spec"]["helpers"][5]["robot_id"]
    assert summarize.invalid_reason(full) == ""
    assert summarize.invalid_reason(short) == f"invalid: no answer from {missing}"
    analysis = summarize.analyse([full, short], GRID, execute_offers=False, resamples=50)
    assert analysis["errors"] == 1 and analysis["answers"] == 6
    assert analysis["failed"] == [{"seed": 2, "error": f"invalid: no answer from {missing}"}]
    text = summarize.markdown({"run": analysis})
    assert "2 trials (1 failed to run or invalid)" in text
    assert f"seed 2: invalid: no answer from {missing}" in text


def test_the_run_summary_counts_failed_and_invalid_trials_and_an_early_stop(tmp_path):
    good = _record(3)
    failed = [{"trial": "trial_000004", "seed": 4, "error": "fleet processes exited: x"},
              dict(_record(5, answered=5), error="invalid: no answer from forklift_6",
                   invalid=True)]
    summary = write_summary(tmp_path, [good], GRID, failed=failed,
                            stopped="forklift_2 exited again after 3 restarts")
    assert summary.trials == 1                      # the figures: the valid trial only
    text = (tmp_path / "summary.md").read_text()
    assert "3 trials (2 failed to run or invalid)" in text, text
    assert "seed 4: fleet processes exited: x" in text
    assert "seed 5: invalid: no answer from forklift_6" in text
    assert "The run stopped early**: forklift_2 exited again after 3 restarts" in text


def _spec(name: str, code: str) -> ProcessSpec:
    return ProcessSpec(name, [sys.executable, "-c", code], "robot")


def _wait_dead(procs: FleetProcesses, names: set[str]) -> None:
    deadline = time.monotonic() + 30
    while set(procs.dead()) < names:
        assert time.monotonic() < deadline, procs.dead()
        time.sleep(0.02)


def test_dead_fleet_processes_are_started_again_a_bounded_number_of_times(tmp_path):
    import os

    procs = FleetProcesses([_spec("crashy", "print('boom'); raise SystemExit(1)"),
                            _spec("steady", "import time; time.sleep(60)")],
                           tmp_path / "logs", dict(os.environ))
    try:
        for attempt in range(2):
            _wait_dead(procs, {"crashy"})
            assert procs.respawn(max_respawns=2) == ["crashy"]
            assert procs.respawns == {"crashy": attempt + 1}
        _wait_dead(procs, {"crashy"})
        with pytest.raises(FleetDown, match="crashy exited .* again after 2 restarts: boom"):
            procs.respawn(max_respawns=2)
        assert "steady" not in procs.dead()
        assert (tmp_path / "logs" / "crashy.log").read_text().count("boom") == 3  # appended
    finally:
        procs.stop(grace=1.0)


def test_a_configuration_error_is_not_respawned(tmp_path):
    import os

    procs = FleetProcesses([_spec("robot_1", "import sys; print('bad key robot_1', "
                                              "file=sys.stderr); sys.exit(2)")],
                           tmp_path / "logs", dict(os.environ))
    try:
        _wait_dead(procs, {"robot_1"})
        with pytest.raises(FleetDown, match="configuration error .*: bad key robot_1"):
            procs.respawn()
    finally:
        procs.stop(grace=1.0)


def test_bags_without_metadata_are_removed_and_complete_ones_kept(tmp_path):
    bags = tmp_path / "bags"
    (bags / "trial_000001").mkdir(parents=True)
    (bags / "trial_000001" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bags / "trial_000002").mkdir()
    (bags / "trial_000002" / "trial_000002_0.mcap").write_bytes(b"")    # killed: 0 bytes
    assert remove_incomplete_bags(bags) == ["trial_000002"]
    assert sorted(p.name for p in bags.iterdir()) == ["trial_000001"]
    assert remove_incomplete_bags(tmp_path / "none") == []
