"""The planner node as a real process: concurrent PlanPath calls over DDS, clean Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
srv_module = pytest.importorskip("help_msgs.srv")

from help_msgs.msg import GridCell, Region  # noqa: E402
from stl_planner.gridmap import GridMap, default_map_path  # noqa: E402
from stl_planner.planner import plan  # noqa: E402

PlanPath = srv_module.PlanPath
CONFIG = Path(__file__).resolve().parents[1] / "config" / "planner.yaml"
SPEC = "pnp(shelf_a, dock_west) & pnp(shelf_e, dock_east)"
SLOW_SPEC = "F[10,40](shelf_a) & F[20,45](shelf_f) & G[0,30](~dock_south)"
HELP_REGIONS = {"site": [[7, 5]], "drop": [[7, 4]]}


def _request(start, spec, help_spec="", encoding="", time_limit=0.0, regions=None):
    req = PlanPath.Request()
    req.start = GridCell(x=start[0], y=start[1])
    req.spec = spec
    req.help_spec = help_spec
    req.encoding = encoding
    req.time_limit = time_limit
    req.extra_regions = [Region(name=name, cells=[GridCell(x=x, y=y) for x, y in cells])
                         for name, cells in (regions or {}).items()]
    return req


@pytest.fixture(scope="module")
def planner_process(tmp_path_factory):
    domain_id = 1 + (os.getpid() + 50) % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = tmp_path_factory.mktemp("planner") / "planner.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "stl_planner.planner_node", "--ros-args", "--params-file",
             str(CONFIG), "-p", "max_workers:=2", "-p", "default_time_limit:=20.0"],
            env=env, stdout=out, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("planner_test_client", context=context)
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield proc, node, executor, log
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_concurrent_requests_and_clean_shutdown(planner_process):
    proc, node, executor, log = planner_process
    client = node.create_client(PlanPath, "/planner/plan_path")
    deadline = time.monotonic() + 60
    while not client.wait_for_service(timeout_sec=1.0):
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, "planner service did not come up\n" + log.read_text()

    cases = {
        "slow": _request((13, 4), SLOW_SPEC, encoding="general", time_limit=2.0),
        "orig": _request((13, 4), SPEC),
        "help": _request((13, 4), SPEC, help_spec="pnp(site, drop)", regions=HELP_REGIONS),
        "orig2": _request((0, 0), "F(dock_east) & F(shelf_c)", encoding="general"),
        "bad": _request((2, 2), "F(nowhere)"),
    }
    futures = {}
    done_at: dict[str, float] = {}
    t0 = time.monotonic()
    for name, req in cases.items():
        futures[name] = client.call_async(req)
        futures[name].add_done_callback(
            lambda _f, n=name: done_at.setdefault(n, time.monotonic() - t0))
        if name == "slow":
            time.sleep(0.3)  # make sure the slow solve holds a worker first
    while len(done_at) < len(cases) and time.monotonic() - t0 < 90:
        executor.spin_once(timeout_sec=0.1)
    assert len(done_at) == len(cases), (done_at, log.read_text())
    results = {name: f.result() for name, f in futures.items()}

    # a slow solve neither blocks the others nor runs past its time limit
    assert results["slow"].status == "timeout"
    assert done_at["orig"] < done_at["slow"] and done_at["help"] < done_at["slow"]
    assert results["bad"].status == "error"
    assert "start [2, 2] is an obstacle" in results["bad"].message

    grid = GridMap.load(default_map_path())
    expected = {
        "orig": plan(grid, (13, 4), SPEC),
        "help": plan(grid, (13, 4), SPEC, help_spec="pnp(site, drop)",
                     extra_regions=HELP_REGIONS),
        "orig2": plan(grid, (0, 0), "F(dock_east) & F(shelf_c)", encoding="general"),
    }
    for name, want in expected.items():
        got = results[name]
        assert got.status == want.status == "optimal"
        assert [(c.x, c.y) for c in got.path] == [tuple(c) for c in want.path]
        assert (got.makespan, got.moves, got.objective, got.encoding) == (
            want.makespan, want.moves, want.objective, want.encoding)
    got, want = results["help"], expected["help"]
    assert (got.tau_help, got.tau_new, got.orig_makespan) == (
        want.tau_help, want.tau_new, want.orig_makespan)
    assert [(c.x, c.y) for c in got.orig_path] == [tuple(c) for c in want.orig_path]
    assert results["orig"].tau_help == -1 and results["orig"].orig_path == []

    # Ctrl-C: the node and its solver processes exit cleanly
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0
    text = log.read_text()
    assert "Traceback" not in text, text
    assert "serving /planner/plan_path" in text
