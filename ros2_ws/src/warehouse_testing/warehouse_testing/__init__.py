"""Test support for the project's multi-process tests (see README.md of this package)."""

from warehouse_testing import domains, processes, readiness, strict
from warehouse_testing.domains import DomainLease, allocate, ros_env
from warehouse_testing.processes import ManagedProcess, ProcessGroup, assert_logs_clean
from warehouse_testing.readiness import (
    Condition,
    EventLog,
    NotReady,
    assert_never,
    matched,
    nodes,
    predicate,
    publishers,
    republishing,
    services,
    subscribers,
    topics,
    wait_for,
)
from warehouse_testing.ros import CallbackError, TestNode
from warehouse_testing.strict import is_strict, optional_dependency, optional_file, unavailable

__all__ = [
    "CallbackError", "Condition", "DomainLease", "EventLog", "ManagedProcess", "NotReady",
    "ProcessGroup", "TestNode", "allocate", "assert_logs_clean", "assert_never", "domains",
    "is_strict", "matched", "nodes", "optional_dependency", "optional_file", "predicate",
    "processes", "publishers", "readiness", "republishing", "ros_env", "services", "strict",
    "subscribers", "topics", "unavailable", "wait_for",
]
