"""Fleet file checks, launcher command lines, clean Ctrl-C stop, and the launch files."""

from __future__ import annotations

import importlib.util
import os
import py_compile
import re
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from warehouse_bringup import fleet
from warehouse_testing import assert_logs_clean, predicate, wait_for

PACKAGE = Path(__file__).resolve().parents[1]
ROOT = PACKAGE.parents[2]
DEMO = PACKAGE / "config" / "fleet_demo.yaml"


def test_demo_fleet_is_valid_and_has_a_blocked_picker_and_three_forklifts():
    demo = fleet.load_fleet(DEMO)
    types = [r["robot_type"] for r in demo.robots]
    assert types.count("forklift") >= 3 and "mobile_picker" in types
    # the pallet blocks mobile_1's way to its task: aisle 2 between (7, 0) and shelf_d (7, 6)
    assert demo.simulator["scenario"]["pallets"] == [{"id": "blocker", "cell": [7, 4]}]
    picker = next(r for r in demo.robots if r["id"] == "mobile_1")
    assert picker["start_cell"] == [7, 0] and picker["tasks"] == ["F(shelf_d)"]
    robots = fleet.scenario_robots(demo)
    assert {"id": "mobile_1", "type": "mobile_picker", "start": [7, 0],
            "capabilities": "can navigate; cannot lift pallets"} in robots


def test_fleet_errors_are_readable():
    with pytest.raises(fleet.FleetError, match="non-empty list"):
        fleet.fleet_from_dict({"robots": []})
    with pytest.raises(fleet.FleetError, match="appears twice"):
        fleet.fleet_from_dict({"robots": [{"id": "a"}, {"id": "a"}]})
    with pytest.raises(fleet.FleetError, match="unknown parameters \\['speed'\\]"):
        fleet.fleet_from_dict({"robots": [{"id": "a", "speed": 3}]})
    with pytest.raises(fleet.FleetError, match="single ROS name segment"):
        fleet.fleet_from_dict({"robots": [{"id": "a/b"}]})
    with pytest.raises(fleet.FleetError, match="cannot read"):
        fleet.load_fleet("/nonexistent/fleet.yaml")
    with pytest.raises(fleet.FleetError, match="'llm.parameters' must be a mapping"):
        fleet.fleet_from_dict({"llm": {"parameters": [1]}, "robots": [{"id": "a"}]})


def test_the_llm_section_configures_the_shared_llm_node():
    spec = fleet.fleet_from_dict({
        "llm": {"parameters": {"memo_entries": 0, "n_threads": 2}},
        "defaults": {"llm_backend": "llm"},
        "robots": [{"id": "f1", "llm_n_ctx": 4096}, {"id": "m1"}],
    })
    node = fleet.llm_node_process(spec, python="python")
    assert node is not None and node.argv[:3] == ["python", "-m", "help_agent.llm_node"]
    assert {"memo_entries:=0", "n_threads:=2", "n_ctx:=4096"} <= set(node.argv)
    without = fleet.fleet_from_dict({"llm": {"parameters": {"memo_entries": 0}},
                                     "robots": [{"id": "f1"}]})
    assert fleet.llm_node_process(without) is None          # no robot uses llm: no node


def test_processes_give_every_robot_its_namespace_and_parameters(tmp_path):
    spec = fleet.fleet_from_dict({
        "planner": {"enabled": False},
        "simulator": {"enabled": False},
        "defaults": {"strategy": "closest"},
        "robots": [{"id": "f1", "start_cell": [0, 9], "tasks": ["F[0,30](dock_west)"],
                    "capabilities": "can navigate; can lift pallets"},
                   {"id": "m1", "tasks": []}],
    })
    procs = fleet.processes(spec, python="python", scenario_dir=str(tmp_path))
    assert [p.name for p in procs] == ["f1", "m1"]
    argv = procs[0].argv
    assert argv[:3] == ["python", "-m", "help_agent.robot_node"]
    assert "__ns:=/f1" in argv and "__node:=help_agent" in argv
    assert "strategy:=closest" in argv and "start_cell:=[0, 9]" in argv
    assert "tasks:=['F[0,30](dock_west)']" in argv
    assert "capabilities:=can navigate; can lift pallets" in argv
    assert not any(a.startswith("tasks:=") for a in procs[1].argv)   # [] keeps the default
    # a parameter value survives the YAML round trip ROS applies to -p values
    value = next(a for a in argv if a.startswith("tasks:=")).split(":=", 1)[1]
    assert yaml.safe_load(value) == ["F[0,30](dock_west)"]


def test_enabled_true_for_a_missing_module_is_an_error():
    spec = fleet.fleet_from_dict({"robots": [{"id": "a"}],
                                  "per_robot_nodes": [{"module": "no_such.module",
                                                       "enabled": True}]})
    with pytest.raises(fleet.FleetError, match="cannot be imported"):
        fleet.processes(spec)


@pytest.mark.multiprocess
def test_launch_fleet_stops_every_process_cleanly_on_ctrl_c(tmp_path, ros_env):
    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(yaml.safe_dump({
        "planner": {"enabled": False}, "simulator": {"enabled": False},
        "robots": [{"id": "fleet_test_a"}, {"id": "fleet_test_b", "robot_type": "mobile_picker",
                                             "capabilities": "can navigate; cannot lift"}],
    }))
    logs = tmp_path / "logs"
    proc = subprocess.Popen([str(ROOT / "scripts" / "launch_fleet.sh"), str(fleet_file),
                             "--log-dir", str(logs), "--settle", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=ros_env)

    def texts() -> list[str]:
        return [p.read_text() for p in logs.glob("*.log")] if logs.exists() else []

    try:
        wait_for(None, predicate("both robots logged 'started'",
                                 lambda: len(texts()) == 2
                                 and all('"event": "started"' in t for t in texts()),
                                 seen=lambda: repr(texts())),
                 timeout=90, processes=[proc])
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    pids = [int(p) for p in re.findall(r"started \S+ \(pid (\d+)\)", out)]
    assert len(pids) == 2 and "[fleet] stopped" in out
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert_logs_clean(logs.glob("*.log"))


@pytest.mark.parametrize("name", ["robot.launch.py", "fleet.launch.py"])
def test_launch_files(name):
    path = PACKAGE / "launch" / name
    py_compile.compile(str(path), doraise=True)
    if importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None:
        # not a missing dependency of this install: the PyPI wheels have no launch packages
        pytest.skip("launch/launch_ros are not installed (PyPI wheels); syntax checked only")
    module_spec = importlib.util.spec_from_file_location(name.replace(".", "_"), path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    assert module.generate_launch_description().entities


def test_robot_yaml_lists_every_parameter_with_its_default():
    from help_agent.parameters import PARAMETERS

    robot_yaml = ROOT / "ros2_ws" / "src" / "help_agent" / "config" / "robot.yaml"
    data = yaml.safe_load(robot_yaml.read_text())
    params = data["/**/help_agent"]["ros__parameters"]
    assert set(params) == set(PARAMETERS) - {"test_drop_confirmations", "test_offer_delay",
                                             "test_crash_after_offer"}
    for name, value in params.items():
        default = PARAMETERS[name][0]
        if name not in ("robot_type", "start_cell", "tasks"):   # the example's own robot
            assert value == default, name
