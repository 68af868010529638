"""help_agent.robot_node with its two I/O hooks wired to help_common.secure_io.

Test support for tests/test_security_fleet.py, and the reference for wiring robot_node itself
(README, Security): every publisher signs as the robot, every subscription verifies before the
robot's callback sees the message. Run like robot_node: ``python tests/signed_robot_node.py
--ros-args -r __ns:=/forklift_1 ...``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import SetParametersResult

from help_agent import robot_node
from help_common import auth
from help_common.secure_io import (
    AuthContext,
    auth_from_node,
    make_signed_publisher,
    make_verified_subscription,
)
from help_msgs.msg import Conflict, RobotState

#: Paths a caller could point the robot elsewhere with, read-only in auth mode enforce (robot_id,
#: planner_service, event_log and the test_* parameters are read-only in every mode already;
#: map_file stays settable because the Experiment-2 runner sets it per trial).
ENFORCE_READ_ONLY = frozenset({"model_path", "llm_service"})


class SignedRobotNode(robot_node.RobotNode):
    """RobotNode whose ``_make_publisher`` / ``_make_subscription`` sign and verify, whose
    ``~/reset`` is off and whose path parameters are read-only in auth mode enforce."""

    def _auth_context(self) -> AuthContext:
        # the hooks run inside RobotNode.__init__, after robot_id is known
        ctx = getattr(self, "_auth", None)
        if ctx is None:
            ctx = self._auth = auth_from_node(self, self.robot_id)
        return ctx

    def _make_publisher(self, msg_type: type, topic: str, qos: Any):
        return make_signed_publisher(self, msg_type, topic, qos, self._auth_context().signer)

    def _make_subscription(self, msg_type: type, topic: str,
                           callback: Callable[[Any], None], qos: Any):
        ctx = self._auth_context()
        claim = None                  # the default: the id the message speaks for
        if msg_type is Conflict:      # only this robot's own detector (or the operator)
            claim = lambda _m: (auth.detector_id(self.robot_id), auth.OPERATOR_ID)  # noqa: E731
        elif msg_type is RobotState and topic.startswith("/"):   # /<robot>/state: that robot
            owner = topic.strip("/").split("/")[0]
            claim = lambda _m: owner  # noqa: E731
        return make_verified_subscription(self, msg_type, topic, self._guarded(topic, callback),
                                          qos, ctx.verifier, claimed_id=claim, mode=ctx.mode,
                                          stats=ctx.stats)

    def _validate_parameters(self, params: list) -> SetParametersResult:
        if self._auth_context().enforcing:
            for p in params:
                if p.name in ENFORCE_READ_ONLY and p.value != self.values.get(p.name):
                    return SetParametersResult(
                        successful=False, reason=f"{p.name} is read-only in auth mode enforce")
        return super()._validate_parameters(params)

    def _on_reset_service(self, request, response):
        if self._auth_context().enforcing:
            response.success = False
            response.message = "~/reset is disabled in auth mode enforce (restart the robot)"
            return response
        return super()._on_reset_service(request, response)


if __name__ == "__main__":
    robot_node.RobotNode = SignedRobotNode
    sys.exit(robot_node.main())
