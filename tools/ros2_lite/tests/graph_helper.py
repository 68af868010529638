"""Stand-in nodes for the graph-listing tests: several nodes in one process, each with a
publisher, a subscriber, two service servers and a client, like a robot's agent.

Node i of `--prefix P --count N` is `/P_i/agent`; its endpoints are those of
expected_endpoints('/P_i'). Prints one JSON line {"ready": true} once all nodes exist.
Uses the default Fast DDS discovery settings (no fast-announce profile): the listings
must cope with peers and endpoints that arrive late.
"""

from __future__ import annotations

import argparse
import json
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger


def expected_endpoints(namespace: str) -> dict[str, list[tuple[str, str]]]:
    """Section of `ros2 node info` -> (name, type) entries the stand-in creates there."""
    return {
        'Subscribers': [(f'{namespace}/help/requests', 'std_msgs/msg/String')],
        'Publishers': [(f'{namespace}/state', 'std_msgs/msg/String')],
        'Service Servers': [(f'{namespace}/agent/ping', 'std_srvs/srv/Trigger'),
                            (f'{namespace}/agent/set_mode', 'std_srvs/srv/SetBool')],
        'Service Clients': [(f'{namespace}/planner/plan', 'std_srvs/srv/Trigger')],
    }


def make_node(namespace: str) -> Node:
    """One agent-like node with the endpoints of expected_endpoints(namespace)."""
    node = rclpy.create_node('agent', namespace=namespace)
    node.create_publisher(String, 'state', 10)
    node.create_subscription(String, 'help/requests', lambda _msg: None, 10)
    node.create_service(Trigger, '~/ping', lambda _req, res: res)
    node.create_service(SetBool, '~/set_mode', lambda _req, res: res)
    node.create_client(Trigger, 'planner/plan')
    return node


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--prefix', required=True)
    parser.add_argument('--count', type=int, default=3)
    args = parser.parse_args()
    rclpy.init()
    executor = SingleThreadedExecutor()
    nodes = [make_node(f'/{args.prefix}_{i}') for i in range(args.count)]
    for node in nodes:
        executor.add_node(node)
    sys.stdout.write(json.dumps({'ready': True}) + '\n')
    sys.stdout.flush()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
