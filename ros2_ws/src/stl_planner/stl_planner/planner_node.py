"""ROS 2 node ``planner``: serves help_msgs/srv/PlanPath with the STL -> MILP planner.

Run it in the ``/planner`` namespace (the default when no ``__ns`` remap is given), so the
relative service name ``plan_path`` resolves to ``/planner/plan_path``::

    python -m stl_planner.planner_node --ros-args --params-file config/planner.yaml

Parameters (declared with defaults, see config/planner.yaml): ``map_file`` ("" = the shipped
warehouse map), ``default_horizon`` (50), ``default_time_limit`` (10.0 s), ``max_workers`` (2),
the request bounds ``max_cells_times_horizon`` and ``max_time_limit`` (30 s), the admission
rule ``max_per_client`` (1) and ``max_queue_per_client`` (4), and ``auth_mode`` / ``keystore``
(``help_common.secure_io``). Solves run in ``solver_pool.SolverPool``: a timed-out solve is
killed with its worker, a crashed worker is replaced, oversized requests are refused with a
clear message, each client gets its fair share of the workers; the node itself stays
responsive. Requests and answers are signed (``plan_auth``): in auth mode enforce a request
not signed by its ``client_id`` is refused, and every answer is signed as ``planner``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from help_common import auth, names
from help_common.convert import cell_from_msg, cells_to_msgs, regions_from_msgs
from help_common.node_main import spin_node
from help_common.secure_io import auth_from_node
from help_msgs.srv import PlanPath
from stl_planner.gridmap import MapError, default_map_path
from stl_planner.plan_auth import RefusalLog, authenticate, bind_response
from stl_planner.solver_pool import (
    Admission,
    RequestLimits,
    SolverPool,
    client_key,
    error_result,
    grid_from_text,
)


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
        declare("max_time_limit", RequestLimits.max_time_limit,
                "largest time_limit of one request (s): the solver time one call may cost",
                fixed=True)
        declare("max_per_client", Admission.max_per_client,
                "concurrent solves of one client_id", fixed=True)
        declare("max_queue_per_client", Admission.max_queue_per_client,
                "requests of one client_id that may wait for a solver (more: refused)",
                fixed=True)
        self.auth = auth_from_node(self, auth.PLANNER_ID)
        self.refusals = RefusalLog()
        map_file = self.get_parameter("map_file").value or str(default_map_path())
        try:
            self.map_text = Path(map_file).read_text(encoding="utf-8")
            grid_from_text(self.map_text)  # validate now, fail loudly at startup
        except (OSError, MapError) as err:
            raise SystemExit(f"planner: cannot load map {map_file}: {err}") from None
        self.max_workers = max(1, int(self.get_parameter("max_workers").value))
        limits = RequestLimits(
            max_cells_times_horizon=int(self.get_parameter("max_cells_times_horizon").value),
            max_time_limit=float(self.get_parameter("max_time_limit").value))
        admission = Admission(
            max_per_client=max(1, int(self.get_parameter("max_per_client").value)),
            max_queue_per_client=max(0, int(self.get_parameter("max_queue_per_client").value)))
        self.pool = SolverPool(self.max_workers, limits=limits, admission=admission)
        # every admitted request blocks an executor thread while it waits or solves: with
        # fewer threads, one client's queued requests would hold them all and a second
        # client's request would not even reach the admission rule
        self.threads = self.max_workers + admission.max_waiting + 2
        self.srv = self.create_service(PlanPath, names.PLANNER_SERVICE_RELATIVE,
                                       self._on_request, callback_group=ReentrantCallbackGroup())
        self.get_logger().info(
            f"serving {self.srv.service_name} on map {map_file} with {self.max_workers} solver "
            f"processes, {admission.max_per_client} solve(s) and {admission.max_queue_per_client}"
            f" waiting per client, time limits up to {limits.max_time_limit:g} s, auth "
            f"{self.auth.mode}")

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
        """Authenticate, admit and solve; the answer is always bound to the request and
        signed. Never raises: a failure becomes an ``error`` answer."""
        service = self.srv.service_name
        client = client_key(req.client_id)
        try:
            check = authenticate(req, service, self.auth.mode, self.auth.verifier)
            if check.verdict is not None and self.auth.stats.count(check.verdict):
                action = "refused" if check.refuse else "served (auth warn)"
                self.get_logger().warning(
                    f"{action} a request on {service} from {client!r} signed by "
                    f"{check.verdict.signer[:64] or 'nobody'}: {check.verdict.reason}; further "
                    "ones from this sender are counted, logged again in 60 s")
            if check.refuse:
                result = error_result("error", check.refuse, req.encoding)
            else:
                client = check.client
                request = self._request_dict(req)
                result = self.pool.solve(request, client_id=client)
            fill_response(resp, result)
        except Exception as exc:  # noqa: BLE001 - the planner must answer, not crash
            fill_response(resp, error_result(
                "error", f"planner failed: {type(exc).__name__}: {str(exc)[:200]}"))
        self._log_answer(client, req, resp)
        try:
            bind_response(resp, req, self.auth.signer, service)
        except Exception as exc:  # noqa: BLE001 - an unsigned answer is refused by robots
            self.get_logger().error(f"cannot sign the answer: {exc!r}")
        return resp

    def _log_answer(self, client: str, req: PlanPath.Request, resp: PlanPath.Response) -> None:
        """One line per solved request; refusals rate-limited per client (a flood of refused
        requests must not flood the log)."""
        if resp.message.startswith(("request refused", "request not authentic")):
            count = self.refusals.due(client, resp.message.split(":", 2)[1][:40],
                                      time.monotonic())
            if count:
                self.get_logger().warning(
                    f"{count} request(s) from {client or '<unnamed>'!r} refused: "
                    f"{resp.message[:300]}")
            return
        self.get_logger().info(
            f"plan for {client or '<unnamed>'!r} from [{req.start.x}, {req.start.y}]: "
            f"{resp.status} (T={resp.makespan}, {resp.encoding}, {resp.solve_seconds:.3f} s)"
            + (f": {resp.message[:300]}" if resp.status != "optimal" and resp.message else ""))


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
                  num_threads=node.threads))


if __name__ == "__main__":
    main()
