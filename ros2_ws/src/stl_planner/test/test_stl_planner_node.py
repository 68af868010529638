"""The planner node as a real process: concurrent PlanPath calls over DDS, clean Ctrl-C."""

from __future__ import annotations

import signal
import sys
import textwrap
import time
from pathlib import Path

import pytest

from help_msgs.msg import GridCell, Region
from help_msgs.srv import PlanPath
from stl_planner.gridmap import GridMap, default_map_path
from stl_planner.planner import plan
from warehouse_testing import ProcessGroup, TestNode, predicate, services, wait_for

pytestmark = pytest.mark.multiprocess

CONFIG = Path(__file__).resolve().parents[1] / "config" / "planner.yaml"
SPEC = "pnp(shelf_a, dock_west) & pnp(shelf_e, dock_east)"
HELP_REGIONS = {"site": [[7, 5]], "drop": [[7, 4]]}
#: Test instrumentation loaded into the planner and its spawned solver workers (sitecustomize
#: on their PYTHONPATH): a request whose spec names ``hang_here`` never finishes in its worker
#: (a provably slow solve), one naming ``crash_here`` kills its worker. Everything else runs
#: the real planner. Workers' stdout is not the node's log, so marks go to a file.
INJECTION = textwrap.dedent("""
    import os
    import time

    import stl_planner.solver_pool as _pool

    _real = _pool.solve_request

    def _mark(what):
        with open(os.environ["PLANNER_TEST_MARKS"], "a") as marks:
            marks.write(what + "\\n")

    def _injected(request):
        spec = request.get("spec") or ""
        if "hang_here" in spec:
            _mark("INJECTED_HANG")
            time.sleep(3600)
        if "crash_here" in spec:
            _mark("INJECTED_CRASH")
            os._exit(3)
        return _real(request)

    _pool.solve_request = _injected
""")


def _request(start, spec, help_spec="", encoding="", time_limit=0.0, regions=None,
             client_id=""):
    req = PlanPath.Request(client_id=client_id)
    req.start = GridCell(x=start[0], y=start[1])
    req.spec = spec
    req.help_spec = help_spec
    req.encoding = encoding
    req.time_limit = time_limit
    req.extra_regions = [Region(name=name, cells=[GridCell(x=x, y=y) for x, y in cells])
                         for name, cells in (regions or {}).items()]
    return req


@pytest.fixture(scope="module")
def planner_process(ros_env, ros_domain, tmp_path_factory):
    inject = tmp_path_factory.mktemp("inject")
    (inject / "sitecustomize.py").write_text(INJECTION)
    marks = inject / "marks.txt"
    marks.touch()
    env = dict(ros_env, PYTHONPATH=f"{inject}:{ros_env.get('PYTHONPATH', '')}",
               PLANNER_TEST_MARKS=str(marks))
    group = ProcessGroup(tmp_path_factory.mktemp("planner"), env)
    proc = group.start("planner", [
        sys.executable, "-m", "stl_planner.planner_node", "--ros-args", "--params-file",
        str(CONFIG), "-p", "max_workers:=2", "-p", "default_time_limit:=20.0"])
    node = TestNode(ros_domain, "planner_test_client")
    try:
        yield proc, node, marks
    finally:
        node.close()
        group.stop()
    group.assert_healthy()


def test_concurrent_requests_and_clean_shutdown(planner_process):
    proc, node, marks = planner_process
    client = node.node.create_client(PlanPath, "/planner/plan_path")
    wait_for(node, services("/planner/plan_path"), timeout=90, processes=[proc])
    assert client.wait_for_service(timeout_sec=60)

    cases = {
        "slow": _request((13, 4), "F(hang_here)", time_limit=1.0),
        "crash": _request((13, 4), "F(crash_here)", time_limit=5.0),
        "orig": _request((13, 4), SPEC),
        "help": _request((13, 4), SPEC, help_spec="pnp(site, drop)", regions=HELP_REGIONS),
        "orig2": _request((0, 0), "F(dock_east) & F(shelf_c)", encoding="general"),
        "bad": _request((2, 2), "F(nowhere)"),
    }
    futures = {}
    done_at: dict[str, float] = {}
    t0 = time.monotonic()
    for name, req in cases.items():
        req.client_id = f"client_{name}"     # six robots: one solve at a time per client
        futures[name] = client.call_async(req)
        futures[name].add_done_callback(
            lambda _f, n=name: done_at.setdefault(n, time.monotonic() - t0))
        if name == "slow":   # the hanging solve holds a worker before the others are sent
            wait_for(node, predicate("the slow solve in a worker",
                                     lambda: "INJECTED_HANG" in marks.read_text(),
                                     seen=proc.log_tail), timeout=90, processes=[proc])
    wait_for(node, predicate("every answer", lambda: len(done_at) == len(cases),
                             seen=lambda: f"answered: {sorted(done_at)}"),
             timeout=120, processes=[proc])
    results = {name: f.result() for name, f in futures.items()}

    # a hanging solve neither blocks the others nor runs past its time limit (+ grace): its
    # worker is stopped; a crashed worker fails only its own request
    assert results["slow"].status == "timeout", results["slow"].message
    assert "exceeded the time limit of 1 s" in results["slow"].message
    assert all(done_at[n] < done_at["slow"] for n in ("orig", "help", "orig2", "bad")), done_at
    assert results["crash"].status == "error"
    # the pool sees the EOF on the pipe or the dead process first, whichever comes first
    assert results["crash"].message.startswith(("solver process died", "solver process lost"))
    assert results["crash"].message.endswith("replaced"), results["crash"].message
    assert "INJECTED_CRASH" in marks.read_text()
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

    # both replaced workers serve again
    after = {}
    for name in ("again1", "again2"):
        after[name] = client.call_async(_request((0, 0), "F(dock_east) & F(shelf_c)",
                                                 encoding="general", client_id=name))
    wait_for(node, predicate("answers after the replacements",
                             lambda: all(f.done() for f in after.values())),
             timeout=120, processes=[proc])
    for future in after.values():
        assert future.result().status == "optimal"
        assert [(c.x, c.y) for c in future.result().path] == [
            tuple(c) for c in expected["orig2"].path]

    # Ctrl-C: the node and its solver processes exit cleanly
    proc.signal(signal.SIGINT)
    assert proc.popen.wait(timeout=30) == 0
    assert "Traceback" not in proc.log_text(), proc.log_text()
    assert "serving /planner/plan_path" in proc.log_text()
