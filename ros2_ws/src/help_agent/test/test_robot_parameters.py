"""The robot's parameter bounds and confined file parameters (issue #27 points 2 and 3), plain
Python: no rclpy node, no DDS.

What a live red team did with ``ros2 param set``: a map_file reason quoted a secret file, "no
such file" vs parse errors told which files exist, a FIFO froze the robot, ``/dev/zero`` ran it
out of memory; oversize capabilities, an infinite bidding window, a huge horizon and a bogus
encoding were all accepted. Each of those is refused here, with a reason.
"""

from __future__ import annotations

import json
import math
import os
import threading

import pytest

from help_agent import robot_config
from help_agent.parameters import (
    BOUNDS,
    ENFORCE_READ_ONLY,
    OPERATOR_ID,
    PARAMETERS,
    READ_ONLY_PARAMS,
    check_bound,
)
from help_agent.protocol import STRATEGIES
from help_agent.reasoning import BACKENDS
from help_common import auth, constants, validation
from help_msgs.msg import HelpRequest, RobotState

SECRET = "db_password: hunter2-very-secret"
MAP = """name: tiny
grid:
  - "...."
  - ".#.."
regions:
  dock: [[3, 1]]
"""


def _values(**changes):
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(changes)
    return robot_config.normalized(values)


def _within(seconds: float, fn, *args, **kwargs):
    """Run ``fn`` in a thread; fail (instead of hanging the suite) when it blocks."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            out["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"{fn.__name__} blocked for more than {seconds} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


# ---------------------------------------------------------------------- the bounds table

def test_bounds_cover_every_parameter_and_every_default_is_within():
    assert set(BOUNDS) == set(PARAMETERS)
    for name, (default, _) in PARAMETERS.items():
        assert check_bound(name, [] if default is None else default) == "", name
        assert BOUNDS[name].describe(), name
    assert robot_config.check_values(_values()) == ""


def test_bounds_are_the_ones_peers_and_the_planner_apply():
    from stl_planner.planner import ENCODINGS
    from stl_planner.solver_pool import RequestLimits

    assert BOUNDS["encoding"].choices == ENCODINGS == constants.PLAN_ENCODINGS
    assert BOUNDS["horizon"].high == RequestLimits().max_horizon == constants.MAX_HORIZON
    assert BOUNDS["plan_time_limit"].high == RequestLimits().max_time_limit
    assert BOUNDS["strategy"].choices == STRATEGIES
    assert BOUNDS["llm_backend"].choices == BACKENDS
    assert BOUNDS["bidding_window"].high == validation.MAX_BIDDING_WINDOW
    assert PARAMETERS["control_signers"][0] == [OPERATOR_ID] == [auth.OPERATOR_ID]
    # what a robot accepts, its peers accept in its messages; one more is refused by both
    limit = BOUNDS["capabilities"].max_len
    for text, ok in (("c" * limit, True), ("c" * (limit + 1), False)):
        assert (check_bound("capabilities", text) == "") is ok
        assert (validation.check_robot_state(RobotState(robot_id="f1",
                                                        capabilities=text)) == "") is ok
        assert (validation.check_request(HelpRequest(request_id="r-1", requester_id="f1",
                                                     requester_capabilities=text)) == "") is ok
    window = BOUNDS["bidding_window"].high
    assert validation.check_request(HelpRequest(request_id="r-1", requester_id="f1",
                                                bidding_window=window)) == ""
    assert check_bound("bidding_window", window * 2)
    tasks = ["F(dock_west)"] * BOUNDS["tasks"].max_items
    assert check_bound("tasks", tasks) == ""
    assert validation.check_robot_state(RobotState(robot_id="f1", task_specs=tasks)) == ""
    assert "entries" in check_bound("tasks", tasks + ["F(dock_west)"])


@pytest.mark.parametrize("name, value, words", [
    ("capabilities", "x" * 100_000, "capabilities has 100000 chars (limit 2000)"),
    ("bidding_window", math.inf, "bidding_window must be a finite number"),
    ("bidding_window", math.nan, "bidding_window must be a finite number"),
    ("bidding_window", 0.0, "bidding_window must be > 0"),
    ("horizon", 100_000_000, "horizon must be <= 1000"),
    ("horizon", True, "horizon must be an integer"),
    ("encoding", "bogus", "encoding 'bogus' is not one of auto, general, compact"),
    ("strategy", "cheapest", "strategy 'cheapest' is not one of"),
    ("llm_backend", "gpt", "llm_backend 'gpt' is not one of"),
    ("plan_time_limit", 1e9, "plan_time_limit must be <="),
    ("robot_type", "", "robot_type must not be empty"),
    ("robot_type", "fork lift", "is not a valid id"),
    ("start_cell", [1, 2, 3], "start_cell must be [x, y]"),
    ("start_cell", [-1, 0], "outside"),
    ("tasks", ["F(a)"] * 65, "tasks has 65 entries"),
    ("tasks", ["x" * 3000], "tasks[0] has 3000 chars"),
    ("llm_service", "not a name", "not a valid ROS service name"),
    ("map_file", "a\x00b", "NUL"),
    ("map_file", "/" + "m" * 5000, "chars (limit 4096)"),
])
def test_red_team_values_are_refused_with_a_reason(name, value, words):
    problem = robot_config.check_change(_values(), [(name, value)], enforcing=False)
    assert words in problem
    assert len(problem) < 400                       # a huge value is not echoed back


def test_enforce_refuses_every_set_parameters_but_a_signed_change_is_checked():
    current = _values()
    assert ENFORCE_READ_ONLY == frozenset(PARAMETERS)
    for name, value in (("capabilities", "can navigate"), ("tasks", ["F(dock_west)"]),
                        ("start_cell", [1, 9]), ("strategy", "closest"),
                        ("llm_backend", "llm"), ("bidding_window", 2.0)):
        assert robot_config.check_change(current, [(name, value)], enforcing=True) == \
            f"{name} is read-only in auth mode enforce: use the signed ~/control service"
        assert robot_config.check_change(current, [(name, value)], enforcing=False) == ""
        assert robot_config.check_change(current, [(name, value)], enforcing=True,
                                         signed=True) == ""
    # the same value again is no change, and a signed change still meets the bounds
    assert robot_config.check_change(current, [("strategy", "optimal")], enforcing=True) == ""
    assert "finite" in robot_config.check_change(current, [("bidding_window", math.inf)],
                                                 enforcing=True, signed=True)
    for name in READ_ONLY_PARAMS - {"control_signers"}:
        assert "read-only after start" in robot_config.check_change(
            current, [(name, "changed")], enforcing=True, signed=True), name


def test_configure_changes_parses_a_bounded_json_object():
    ok, changes = robot_config.configure_changes(json.dumps(
        {"bidding_window": 5, "tasks": ["F(dock_west)"], "start_cell": [1, 9],
         "strategy": "closest"}))
    assert ok == ""
    assert changes == [("bidding_window", 5.0), ("tasks", ["F(dock_west)"]),
                       ("start_cell", [1, 9]), ("strategy", "closest")]
    assert isinstance(changes[0][1], float)
    for argument, words in (("", "not valid JSON"), ("[1, 2]", "JSON object"),
                            ("{}", "non-empty JSON object"), ("[" * 100_000, "not valid JSON"),
                            ("x" * (robot_config.MAX_CONFIGURE_CHARS + 1), "at most"),
                            ('{"nonsense": 1}', "unknown parameter 'nonsense'"),
                            ('{"event_log": "/tmp/x"}', "event_log is read-only"),
                            ('{"map_dir": "/"}', "map_dir is read-only"),
                            ('{"test_crash_after_offer": true}', "read-only"),
                            ('{"horizon": "40"}', "horizon must be an integer"),
                            ('{"horizon": 4.0}', "horizon must be an integer"),
                            ('{"bidding_window": 1e999}', "finite"),
                            ('{"bidding_window": 1' + "0" * 400 + '}', "finite"),
                            ('{"bidding_window": NaN}', "finite")):
        problem, changes = robot_config.configure_changes(argument)
        assert words in problem and changes == [], argument


# ---------------------------------------------------------------------- confined files

@pytest.fixture
def map_dir(tmp_path):
    folder = tmp_path / "maps"
    folder.mkdir()
    (folder / "tiny.yaml").write_text(MAP)
    return folder


def _map_change(path, map_dir) -> str:
    return _within(10.0, robot_config.check_change, _values(map_dir=str(map_dir)),
                   [("map_file", str(path)), ("start_cell", [0, 0])], enforcing=False)


def test_a_map_in_map_dir_or_the_shipped_folder_is_read(map_dir):
    assert _map_change(map_dir / "tiny.yaml", map_dir) == ""
    grid = robot_config.load_grid(str(map_dir / "tiny.yaml"), str(map_dir))
    assert (grid.name, grid.width, grid.height) == ("tiny", 4, 2)
    from stl_planner.gridmap import default_map_path

    assert robot_config.load_grid(str(default_map_path())).name == \
        robot_config.load_grid("").name
    # without map_dir the same file is outside the allowed folders
    assert "not a file under the allowed folders" in robot_config.check_change(
        _values(), [("map_file", str(map_dir / "tiny.yaml"))], enforcing=False)


def test_a_fifo_is_refused_without_blocking(map_dir):
    fifo = map_dir / "pipe.yaml"
    os.mkfifo(fifo)
    assert _map_change(fifo, map_dir) == f"map_file {str(fifo)!r} is not a regular file"


def test_devices_and_proc_files_are_refused(map_dir):
    for path in ("/dev/zero", "/dev/urandom", "/proc/self/status", "/etc/passwd"):
        problem = _map_change(path, map_dir)
        assert "is not a file under the allowed folders" in problem, path
    os.symlink("/dev/zero", map_dir / "zero.yaml")
    assert "is not a file under the allowed folders" in _map_change(map_dir / "zero.yaml",
                                                                     map_dir)
    (map_dir / "sub").mkdir()
    assert "is not a regular file" in _map_change(map_dir / "sub", map_dir)


def test_a_secret_outside_is_not_quoted_and_reads_like_a_missing_file(tmp_path, map_dir):
    secret = tmp_path / "secrets.yaml"
    secret.write_text(SECRET + "\n")
    link = map_dir / "innocent.yaml"
    os.symlink(secret, link)
    missing = tmp_path / "missing.yaml"
    unreadable = tmp_path / "locked.yaml"
    unreadable.write_text(SECRET)
    unreadable.chmod(0)
    reasons = {}
    for path in (secret, link, missing, unreadable, map_dir / ".." / "secrets.yaml"):
        reason = _map_change(path, map_dir)
        assert "hunter2" not in reason and "db_password" not in reason, reason
        reasons[path] = reason.replace(repr(str(path)), "PATH")
    assert len(set(reasons.values())) == 1, reasons     # exists, missing, locked: alike


def test_a_secret_inside_the_folder_is_not_quoted_either(map_dir):
    for name, text in (("plain.yaml", SECRET + "\n"), ("broken.yaml", SECRET + ": [\n"),
                       ("binary.yaml", "\udcff")):
        path = map_dir / name
        path.write_bytes(text.encode("utf-8", "surrogateescape"))
        problem = _map_change(path, map_dir)
        assert problem and "hunter2" not in problem and "db_password" not in problem, problem


def test_a_big_map_is_refused_after_reading_at_most_the_limit(map_dir, monkeypatch):
    big = map_dir / "big.yaml"
    big.write_bytes(b"#" * (robot_config._max_map_bytes() + 1))
    assert "is larger than" in _map_change(big, map_dir)
    # a file that grows after its stat is cut at limit + 1 bytes by the reader itself
    monkeypatch.setattr(robot_config, "_open_regular",
                        lambda real, path, what, limit: (os.open(real, os.O_RDONLY), None))
    with pytest.raises(robot_config.FileRefused, match="larger than 10 bytes"):
        robot_config.read_confined(str(big), [str(map_dir)], what="map_file", limit=10)


def test_startup_refuses_a_map_outside_the_folders(tmp_path):
    outside = tmp_path / "map.yaml"
    outside.write_text(MAP)
    with pytest.raises(SystemExit, match="not a file under the allowed folders"):
        robot_config.startup(_values(map_file=str(outside)), "/forklift_1", test_faults=False)
    assert robot_config.startup(_values(map_file=str(outside), map_dir=str(tmp_path)),
                                "/forklift_1", test_faults=False)[0] == "forklift_1"
    with pytest.raises(SystemExit, match="map_dir '/no/such/folder' is not a folder"):
        robot_config.startup(_values(map_dir="/no/such/folder"), "/forklift_1",
                             test_faults=False)


def test_model_path_is_a_gguf_file_under_the_model_folders(tmp_path):
    models = tmp_path / "models"
    models.mkdir()
    good = models / "m.gguf"
    good.write_bytes(b"GGUF" + b"\0" * 16)
    bad = models / "notes.gguf"
    bad.write_text(SECRET)
    os.mkfifo(models / "pipe.gguf")
    current = _values(model_dir=str(models))
    assert robot_config.check_change(current, [("model_path", str(good))],
                                     enforcing=False) == ""
    for path, words in ((bad, "is not a GGUF file"), (models / "pipe.gguf", "not a regular"),
                        ("/dev/zero", "not a file under the allowed folders"),
                        (tmp_path / "elsewhere.gguf", "not a file under the allowed folders")):
        problem = _within(10.0, robot_config.check_change, current,
                          [("model_path", str(path))], enforcing=False)
        assert words in problem and "hunter2" not in problem, (path, problem)
