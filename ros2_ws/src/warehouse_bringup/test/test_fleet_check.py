"""The fleet file check (issue #26): every bad fleet file the issue lists fails before anything
starts, with its line and key; shipped fleet files pass; a dry run prints the domain, auth mode
and keystore and leaves no file; the domain precedence; ``scripts/test.sh --help``."""

from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import tempfile
from pathlib import Path

import pytest
import yaml

from warehouse_bringup import fleet, fleet_check

PACKAGE = Path(__file__).resolve().parents[1]
ROOT = PACKAGE.parents[2]
DEMO = PACKAGE / "config" / "fleet_demo.yaml"
DEMO_TEXT = DEMO.read_text(encoding="utf-8")


def _problems(text: str) -> list[str]:
    return fleet_check.check_fleet_text(text, "fleet.yaml", base_dir=DEMO.parent)


# (what the issue found, the edit of the demo fleet, the key named, words of the message)
BAD = [
    ("unknown region", ('tasks: ["F(shelf_d)"]', 'tasks: ["F(shelf_z)"]'),
     "robots[0].tasks[0]", "unknown region 'shelf_z'"),
    ("STL syntax error", ('tasks: ["F(shelf_a)"]', 'tasks: ["F(shelf_a) &&"]'),
     "robots[1].tasks[0]", "STL syntax error"),
    ("start cell in a wall", ("start_cell: [7, 0]", "start_cell: [2, 2]"),
     "robots[0].start_cell", "is an obstacle"),
    ("start cell outside the map", ("start_cell: [14, 1]", "start_cell: [15, 1]"),
     "robots[3].start_cell", "outside map"),
    ("horizon: forty", ("horizon: 40", 'horizon: "forty"'),
     "defaults.horizon", "must be an integer"),
    ("simulator parameter typo", ("step_period: 0.5", "step_perod: 0.5"),
     "simulator.parameters.step_perod", "did you mean 'step_period'"),
    ("scenario typo", ("    pallets:\n", "    palets:\n"),
     "simulator.scenario.palets", "did you mean 'pallets'"),
    ("robot type typo", ("robot_type: forklift\n", "robot_type: forklft\n"),
     "robots[2].robot_type", "did you mean 'forklift'"),
    ("top-level typo", ("domain: 7", "domian: 7"), "domian", "did you mean 'domain'"),
    ("defaults typo", ("strategy: optimal", "stratgy: optimal"),
     "defaults.stratgy", "did you mean 'strategy'"),
    ("robot key typo", ("start_cell: [1, 0]", "start_cel: [1, 0]"),
     "robots[1].start_cel", "did you mean 'start_cell'"),
    ("planner section typo", ("planner:\n  enabled: true", "planner:\n  enabld: true"),
     "planner.enabld", "did you mean 'enabled'"),
    ("planner parameter typo", ("parameters: {}", "parameters: {max_worker: 2}"),
     "planner.parameters.max_worker", "did you mean 'max_workers'"),
    ("per-robot node typo", ("parameters: {backend: opencv}", "parameters: {bakend: opencv}"),
     "per_robot_nodes[0].parameters.bakend", "did you mean 'backend'"),
    ("per-robot node key typo", ("    enabled: auto\n    parameters: {backend",
                                 "    enabeld: auto\n    parameters: {backend"),
     "per_robot_nodes[0].enabeld", "did you mean 'enabled'"),
    ("llm parameter typo", ("defaults:", "llm: {parameters: {memo_entrie: 2}}\ndefaults:"),
     "llm.parameters.memo_entrie", "did you mean 'memo_entries'"),
    ("duplicate robot id", ("id: mobile_2", "id: mobile_1"), "robots[1].id", "appears twice"),
    ("bad enabled", ("enabled: true", "enabled: yes please"), "planner.enabled",
     "true, false or auto"),
    ("bad domain", ("domain: 7", "domain: 150"), "domain", "outside"),
    ("bad auth mode", ("# auth: enforce", "auth: enforced"), "auth", "enforced"),
]


@pytest.mark.parametrize("old,new,key,words", [(*b[1], *b[2:]) for b in BAD],
                         ids=[b[0] for b in BAD])
def test_each_bad_fleet_file_fails_naming_the_line_and_the_key(old, new, key, words):
    assert DEMO_TEXT.count(old) >= 1, old
    text = DEMO_TEXT.replace(old, new, 1)
    problems = _problems(text)
    assert len(problems) == 1, problems
    assert problems[0].startswith("fleet.yaml:"), problems
    assert f": {key}: " in problems[0] and words in problems[0], problems
    # the line named is the one that holds the key
    line = int(problems[0].split(":")[1])
    last = [p for p in re.split(r"[.\[\]]", key) if p and not p.isdigit()][-1]
    assert last in text.splitlines()[line - 1], (problems, text.splitlines()[line - 1])


def test_every_problem_is_reported_at_once_and_the_launcher_exits_2(tmp_path, capsys):
    text = (DEMO_TEXT.replace("step_period: 0.5", "step_perod: 0.5")
            .replace('"F(shelf_d)"', '"F(shelf_z)"').replace("horizon: 40", "horizon: forty")
            .replace("robot_type: forklift\n", "robot_type: forklft\n", 1))
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    problems = fleet_check.check_fleet_text(text, str(path))
    assert len(problems) == 4, problems
    lines = [int(p.split(":")[1]) for p in problems]
    assert lines == sorted(lines)                  # in file order
    assert fleet.main([str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "4 problems" in err and "step_perod" in err and "shelf_z" in err \
        and "forklft" in err and "forty" in err
    with pytest.raises(fleet.FleetError, match="4 problems"):
        fleet.load_fleet(path)


def test_structure_errors_and_invalid_yaml_are_problems_not_exceptions():
    assert "not valid YAML" in _problems("robots: [")[0]
    assert "mapping" in _problems("- a\n- b\n")[0]
    assert any("non-empty list" in p for p in _problems("robots: []\n"))
    problems = _problems("robots: [{id: a}, 3]\nsimulator: 4\nper_robot_nodes: [{name: x}]\n"
                         "defaults: [1]\n")
    assert any("robots[1]: must be a mapping" in p for p in problems), problems
    assert any("simulator: must be a mapping" in p for p in problems), problems
    assert any("needs a 'module'" in p for p in problems), problems
    assert any("defaults: must be a mapping" in p for p in problems), problems
    assert any("not a valid robot id" in p for p in _problems("robots: [{id: a/b}]\n"))
    assert any("needs an 'id'" in p for p in _problems("robots: [{robot_type: forklift}]\n"))
    bad_map = _problems("map_file: /nonexistent/map.yaml\nrobots: [{id: a}]\n")
    assert len(bad_map) == 1 and "robots[0].map_file" in bad_map[0], bad_map


def test_a_bad_scenario_is_refused_by_the_simulators_own_loader():
    if importlib.util.find_spec("warehouse_sim") is None:
        pytest.skip("warehouse_sim is not installed")
    text = DEMO_TEXT.replace("{id: blocker, cell: [7, 4]}", "{id: blocker, cell: seven}")
    problems = _problems(text)
    assert len(problems) == 1 and "simulator.scenario" in problems[0], problems
    for cell in ("[2, 2]", "[7, 0]", "[40, 4]"):          # a shelf, mobile_1's start, outside
        text = DEMO_TEXT.replace("cell: [7, 4]", f"cell: {cell}")
        problems = _problems(text)
        assert len(problems) == 1 and "cannot build this world" in problems[0], problems
    problems = _problems(DEMO_TEXT.replace("name: fleet_demo", "name: fleet_demo\n    map: nomap"))
    assert len(problems) == 1 and "simulator.scenario.map" in problems[0], problems


def test_shipped_fleet_files_pass():
    shipped = [p for p in [*PACKAGE.glob("config/*.yaml"), *(ROOT / "docker").glob("*.yaml")]
               if "robots" in (yaml.safe_load(p.read_text()) or {})
               and "services" not in (yaml.safe_load(p.read_text()) or {})]
    assert DEMO in shipped
    for path in shipped:
        assert fleet_check.check_fleet_text(path.read_text(), str(path),
                                            base_dir=path.parent) == [], path
        fleet.load_fleet(path)


def _declared(module: str) -> set[str]:
    """Literal parameter names a node's source declares (declare_parameter / declare / the
    keys of a PARAMETERS table)."""
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin, module
    tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            name = getattr(node.func, "attr", getattr(node.func, "id", ""))
            if name in ("declare_parameter", "declare"):
                found.add(node.args[0].value)
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "PARAMETERS"
                                                for t in node.targets) \
                and isinstance(node.value, ast.Dict):
            found |= {k.value for k in node.value.keys if isinstance(k, ast.Constant)}
    return found


@pytest.mark.parametrize("module", sorted(fleet_check.NODE_PARAMETERS))
def test_node_parameter_tables_match_what_the_nodes_declare(module):
    if importlib.util.find_spec(module.split(".")[0]) is None:
        pytest.skip(f"{module} is not installed")
    table = fleet_check.NODE_PARAMETERS[module]
    declared = _declared(module)
    assert declared, module
    assert declared <= table, f"{module} declares {sorted(declared - table)}: add them"
    # declared outside the literal calls: in a loop (camera.*) or by secure_io.auth_from_node
    indirect = {"keystore", "auth_mode", "camera.mount_height", "camera.mount_back",
                "camera.pitch_deg"}
    assert table - declared <= indirect, f"{module} no longer declares {table - declared}"


def test_dry_run_prints_domain_auth_and_keystore_and_leaves_no_file(tmp_path, monkeypatch,
                                                                   capsys):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert fleet.main([str(DEMO), "--dry-run"]) == 0
    out = capsys.readouterr().out
    keystore = tmp_path / "state" / "warehouse_help" / "keystores" / "fleet_demo"
    assert "ROS_DOMAIN_ID=7 (the fleet file's domain), auth enforce" in out, out
    assert f"keystore {keystore}" in out and "scenario_file:=" in out, out
    assert list(scratch.iterdir()) == [] and not (tmp_path / "state").exists()
    assert fleet.main([str(DEMO), "--dry-run", "--auth", "off", "--domain", "3"]) == 0
    assert "ROS_DOMAIN_ID=3 (--domain), auth off, keystore -" in capsys.readouterr().out


def test_domain_precedence_cli_then_exported_then_file_with_a_warning():
    resolve = fleet.resolve_domain
    assert resolve(None, {}, None) == (None, "default (0)", "")
    assert resolve(None, {}, 7) == (7, "the fleet file's domain", "")
    domain, origin, warning = resolve(None, {"ROS_DOMAIN_ID": "41"}, 7)
    assert (domain, origin) == (41, "$ROS_DOMAIN_ID") and "overrides the fleet file's domain 7" \
        in warning
    assert resolve(None, {"ROS_DOMAIN_ID": "7"}, 7) == (7, "$ROS_DOMAIN_ID", "")
    domain, origin, warning = resolve(3, {"ROS_DOMAIN_ID": "41"}, 7)
    assert (domain, origin) == (3, "--domain")
    assert "exported ROS_DOMAIN_ID 41" in warning and "the fleet file's domain 7" in warning
    assert resolve(3, {}, None) == (3, "--domain", "")
    with pytest.raises(fleet.FleetError, match="ROS_DOMAIN_ID='lots'.*unset it"):
        resolve(None, {"ROS_DOMAIN_ID": "lots"}, 7)
    with pytest.raises(fleet.FleetError, match="outside"):
        resolve(None, {"ROS_DOMAIN_ID": "150"}, 7)


def test_an_exported_domain_wins_over_the_file_and_is_warned_about(monkeypatch, capsys,
                                                                  tmp_path):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setenv("ROS_DOMAIN_ID", "41")
    assert fleet.main([str(DEMO), "--dry-run"]) == 0
    captured = capsys.readouterr()
    assert "ROS_DOMAIN_ID=41 ($ROS_DOMAIN_ID)" in captured.out
    assert "WARNING: ROS domain 41 from $ROS_DOMAIN_ID overrides the fleet file's domain 7" \
        in captured.err


def test_test_sh_help_prints_usage_only():
    proc = subprocess.run([str(ROOT / "scripts" / "test.sh"), "--help"], capture_output=True,
                          text=True, timeout=10)
    assert proc.returncode == 0, proc.stderr
    assert "scripts/test.sh --repeat N" in proc.stdout
    assert "[test]" not in proc.stdout and "pytest" not in proc.stdout.split("\n")[-2] \
        and "usage: " not in proc.stdout, proc.stdout       # no ruff run, no pytest help
