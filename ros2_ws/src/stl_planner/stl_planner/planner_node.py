"""ROS 2 node ``planner``: serves help_msgs/srv/PlanPath with the STL -> MILP planner.

Run it in the ``/planner`` namespace (the default when no ``__ns`` remap is given), so the
relative service name ``plan_path`` resolves to ``/planner/plan_path``::

    python -m stl_planner.planner_node --ros-args --params-file config/planner.yaml

Parameters (declared with defaults, see config/planner.yaml): ``map_file`` ("" = the shipped
warehouse map), ``default_horizon`` (50), ``default_time_limit`` (10.0 s), ``max_workers`` (2)
and ``max_cells_times_horizon`` (request bound). Solves run in ``solver_pool.SolverPool``: a
timed-out solve is killed with its worker, a crashed worker is replaced, oversized requests are
refused with a clear message; the node itself stays responsive.
"""

from __future__ import annotations

import math
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from help_common import names
from help_common.convert import cell_from_msg, cells_to_msgs, regions_from_msgs
from help_common.node_main import spin_node
from help_msgs.srv import PlanPath
from stl_planner.gridmap import MapError, default_map_path
from stl_planner.solver_pool import RequestLimits, SolverPool, grid_from_text


class PlannerNode(Node):
    """PlanPath server: validates, bounds and forwards requests to the solver pool."""

    def __init__(self) -> None:
        super().__init__(names.PLANNER_NODE_NAME, namespace=names.PLANNER_NAMESPACE)
        read_only = ParameterDescriptor(read_only=True)

        def declare(name: str, default, description: str, fixed: bool = False) -> None:
            descriptor = ParameterDescriptor(description=description, read_only=fixed)
            self.declare_parameter(name, default, descriptor if description else read_only)

        declare("map_file", "", "map YAML for requests without map_yaml ('' = shipped map)",
                fixed=True)
        declare("default_horizon", 50, "H when a request says 0")
        declare("default_time_limit", 10.0, "seconds when a request says 0")
        declare("max_workers", 2, "solver processes (concurrent solves)", fixed=True)
        declare("max_cells_times_horizon", RequestLimits.max_cells_times_horizon,
                "largest map cells x horizon of one request", fixed=True)
        map_file = self.get_parameter("map_file").value or str(default_map_path())
        try:
            self.map_text = Path(map_file).read_text(encoding="utf-8")
            grid_from_text(self.map_text)  # validate now, fail loudly at startup
        except (OSError, MapError) as err:
            raise SystemExit(f"planner: cannot load map {map_file}: {err}") from None
        self.max_workers = max(1, int(self.get_parameter("max_workers").value))
        limits = RequestLimits(
            max_cells_times_horizon=int(self.get_parameter("max_cells_times_horizon").value))
        self.pool = SolverPool(self.max_workers, limits=limits)
        self.srv = self.create_service(PlanPath, names.PLANNER_SERVICE_RELATIVE,
                                       self._on_request, callback_group=ReentrantCallbackGroup())
        self.get_logger().info(f"serving {self.srv.service_name} on map {map_file} with "
                               f"{self.max_workers} solver processes")

    def close(self) -> None:
        """Stop the solver processes (a busy one is killed: Ctrl-C never waits for a solve)."""
        self.pool.close()

    def _request_dict(self, req: PlanPath.Request) -> dict:
        horizon = int(req.horizon) or int(self.get_parameter("default_horizon").value)
        limit = float(req.time_limit)
        if limit <= 0 or not math.isfinite(limit):
            limit = float(self.get_parameter("default_time_limit").value)
        return {
            "map_yaml": req.map_yaml or self.map_text,
            "start": cell_from_msg(req.start),
            "spec": req.spec,
            "help_spec": req.help_spec or None,
            "horizon": horizon,
            "encoding": req.encoding or "auto",
            "time_limit": float(limit),
            "extra_regions": {k: [list(c) for c in v]
                              for k, v in regions_from_msgs(req.extra_regions).items()},
        }

    def _on_request(self, req: PlanPath.Request, resp: PlanPath.Response) -> PlanPath.Response:
        request = self._request_dict(req)
        result = self.pool.solve(request)
        fill_response(resp, result)
        self.get_logger().info(
            f"plan from {list(request['start'])}: {resp.status} "
            f"(T={resp.makespan}, {resp.encoding}, {resp.solve_seconds:.3f} s)"
            + (f": {resp.message}" if resp.status not in ("optimal",) and resp.message else ""))
        return resp


def fill_response(resp: PlanPath.Response, r: dict) -> None:
    """Copy a solver result dict into a PlanPath response (-1 for absent integers)."""
    def integer(key: str) -> int:
        value = r.get(key)
        return -1 if value is None else int(value)

    objective = r.get("objective")
    resp.status = str(r.get("status", "error"))
    resp.message = str(r.get("message") or "")
    resp.path = cells_to_msgs(r.get("path") or [])
    resp.makespan = integer("makespan")
    resp.moves = integer("moves")
    resp.objective = math.nan if objective is None else float(objective)
    resp.orig_path = cells_to_msgs(r.get("orig_path") or [])
    resp.orig_makespan = integer("orig_makespan")
    resp.tau_help = integer("tau_help")
    resp.tau_new = integer("tau_new")
    resp.encoding = str(r.get("encoding") or "")
    resp.solve_seconds = float(r.get("solve_seconds") or 0.0)


def main(args: list[str] | None = None) -> None:
    spin_node(PlannerNode, args, before_destroy=lambda node: node.close(),
              executor_factory=lambda node: MultiThreadedExecutor(
                  num_threads=node.max_workers + 2))


if __name__ == "__main__":
    main()
