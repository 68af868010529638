"""A stand-in for the project's nodes, run as a separate process by the CLI tests.

Publishes help requests (reliable) and chatter, latches one robot state (transient
local), serves std_srvs SetBool/Trigger, and prints every received Conflict or
HelpRequest as one JSON line on stdout, so tests can check what the CLI sent.
With --params it also declares the parameters of PARAMS; 'mode' rejects anything but
'auto'/'manual' and 'capacity' is limited to 0..10, so both failure paths of a set exist.
The content of request number i is a pure function of i (see expected_request).
"""

from __future__ import annotations

import argparse
import json
import sys

import rclpy
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from help_msgs.msg import Conflict, GridCell, HelpRequest, RobotState

REQUESTS = '/help/requests'
CHATTER = '/chatter'
STATE = '/robot1/state'
CONFLICTS = '/robot1/conflicts'
PARAMS = {
    'robot_name': 'robot1',
    'capacity': 3,
    'max_speed': 1.5,
    'enabled': True,
    'mode': 'auto',
    'zones': ['dock', 'aisle 3'],
    'limits.lift_height': 2.5,
    'limits.payload_kg': 800,
}
MODES = ('auto', 'manual')


def expected_request(i: int) -> dict:
    """Field values of the i-th published HelpRequest (header left out)."""
    return {
        'request_id': f'req-{i}',
        'requester_id': 'robot1',
        'attempt': i,
        'description': 'pallet blocks aisle 3; need a forklift',
        'conflict_id': 'c-7',
        'conflict_description': 'a pallet stands in the aisle',
        'conflict_cell': {'x': i % 15, 'y': i % 10},
        'conflict_duration': 0,
        'required_capabilities': ['lift pallets', 'navigate'],
        'requester_capabilities': 'can navigate; cannot lift',
        'bidding_window': 1.5,
    }


def build_request(i: int, node: Node) -> HelpRequest:
    """The HelpRequest number i."""
    values = expected_request(i)
    msg = HelpRequest()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.header.frame_id = 'map'
    for key, value in values.items():
        if key == 'conflict_cell':
            msg.conflict_cell = GridCell(**value)
        else:
            setattr(msg, key, value)
    return msg


def emit(record: dict) -> None:
    """One JSON line on stdout."""
    sys.stdout.write(json.dumps(record) + '\n')
    sys.stdout.flush()


class FakeFleet(Node):
    """Publishers, a latched state, services and listeners used by the tests."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__(args.name)
        self.count = 0
        self.limit = args.count
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        if args.publish:
            self.requests = self.create_publisher(HelpRequest, REQUESTS, reliable)
            self.chatter = self.create_publisher(String, CHATTER, reliable)
            self.create_timer(1.0 / args.rate, self.publish_request)
            self.create_timer(0.1, self.publish_chatter)
            self.state = self.create_publisher(RobotState, STATE, latched)
            state = RobotState(robot_id='robot1', robot_type='forklift', status='idle',
                               capabilities='can navigate; can lift pallets',
                               task_specs=['F[0,20] at(dock)'])
            state.cell = GridCell(x=2, y=5)
            state.plan = [GridCell(x=2, y=5), GridCell(x=3, y=5)]
            self.state.publish(state)
        self.create_subscription(Conflict, CONFLICTS, self.on_conflict, reliable)
        if args.listen_requests:
            self.create_subscription(HelpRequest, REQUESTS, self.on_request, reliable)
        self.create_service(SetBool, '/set_flag', self.on_set_flag)
        self.create_service(Trigger, '/trigger', self.on_trigger)
        if args.params:
            self.declare_params()

    def declare_params(self) -> None:
        """The PARAMS, with a range on 'capacity' and a check callback for 'mode'."""
        for name, value in PARAMS.items():
            descriptor = ParameterDescriptor()
            if name == 'capacity':
                descriptor.description = 'pallets the robot can carry'
                descriptor.integer_range = [IntegerRange(from_value=0, to_value=10, step=1)]
            self.declare_parameter(name, value, descriptor)
        self.add_on_set_parameters_callback(self.check_params)

    def check_params(self, params: list) -> SetParametersResult:
        for param in params:
            if param.name == 'mode' and param.value not in MODES:
                return SetParametersResult(
                    successful=False, reason=f"mode must be one of {', '.join(MODES)}")
        return SetParametersResult(successful=True)

    def publish_request(self) -> None:
        if self.limit and self.count >= self.limit:
            return
        self.requests.publish(build_request(self.count, self))
        emit({'published': REQUESTS, 'attempt': self.count})
        self.count += 1

    def publish_chatter(self) -> None:
        self.chatter.publish(String(data=f'hello {self.count}'))

    def on_conflict(self, msg: Conflict) -> None:
        emit({'topic': CONFLICTS, 'conflict_id': msg.conflict_id, 'robot_id': msg.robot_id,
              'cell': [msg.cell.x, msg.cell.y], 'confidence': msg.confidence,
              'duration': msg.duration, 'frame_id': msg.header.frame_id,
              'stamp_sec': msg.header.stamp.sec})

    def on_request(self, msg: HelpRequest) -> None:
        emit({'topic': REQUESTS, 'attempt': msg.attempt, 'request_id': msg.request_id,
              'cell': [msg.conflict_cell.x, msg.conflict_cell.y]})

    def on_set_flag(self, request: SetBool.Request, response: SetBool.Response):
        response.success = request.data
        response.message = f'flag set to {request.data}'
        return response

    def on_trigger(self, _request: Trigger.Request, response: Trigger.Response):
        response.success = True
        response.message = 'triggered'
        return response


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--no-publish', dest='publish', action='store_false')
    parser.add_argument('--rate', type=float, default=10.0, help='help requests per second')
    parser.add_argument('--count', type=int, default=0, help='stop after N requests (0: never)')
    parser.add_argument('--listen-requests', action='store_true')
    parser.add_argument('--params', action='store_true', help='declare the PARAMS')
    parser.add_argument('--name', default='fake_fleet', help='node name')
    args = parser.parse_args()
    rclpy.init()
    node = FakeFleet(args)
    emit({'ready': True})
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
