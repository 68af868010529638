"""Fixtures of every test: an isolated ROS domain, a private rclpy context, process health.

Why: tests that picked domains by pid arithmetic collided with each other and with Linux's
ephemeral ports, and tests that set ``os.environ['ROS_DOMAIN_ID']`` changed the domain of every
later test in the session. See ros2_ws/src/warehouse_testing/README.md.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

_WATCHED_ENV = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY")
#: A test is multi-process (``-m multiprocess``, rerun by ``scripts/test.sh --repeat N``) if it
#: is marked so, uses one of these fixtures, or its module shows one of these signs of starting
#: processes or talking DDS -- so that a module that forgot the marker is still rerun.
_MULTIPROCESS_FIXTURES = frozenset({"ros_domain", "ros_env", "ros_context", "ros_node",
                                    "process_group"})
_MULTIPROCESS_HINTS = ("subprocess.Popen", "ProcessGroup", "rclpy.init", "FleetClient(",
                       "TestNode(", "Experiment(", "fleet_helper", "launch_fleet")


def _module_is_multiprocess(path: Path, cache: dict[Path, bool]) -> bool:
    if path not in cache:
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            text = ""
        cache[path] = any(hint in text for hint in _MULTIPROCESS_HINTS)
    return cache[path]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Add the ``multiprocess`` marker wherever a test starts processes or uses DDS."""
    cache: dict[Path, bool] = {}
    for item in items:
        if item.get_closest_marker("multiprocess"):
            continue
        path = Path(str(item.fspath))
        if (_MULTIPROCESS_FIXTURES & set(getattr(item, "fixturenames", ()))
                or _module_is_multiprocess(path, cache)):
            item.add_marker(pytest.mark.multiprocess)


def _testing():
    """warehouse_testing, or a skip/failure naming the setup step that provides it."""
    try:
        import warehouse_testing
    except ImportError as err:  # the workspace is not built / env.sh not sourced
        pytest.fail(f"warehouse_testing is not importable ({err}); run scripts/setup.sh and "
                    "source scripts/env.sh", pytrace=False)
    return warehouse_testing


@pytest.fixture(scope="module")
def ros_domain() -> Iterator[int]:
    """A ROS domain id (50..101, the test block) that no other test process uses meanwhile."""
    lease = _testing().allocate()
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture(scope="module")
def ros_env(ros_domain: int) -> dict[str, str]:
    """Environment for child processes on ``ros_domain`` (os.environ itself is untouched)."""
    return _testing().ros_env(ros_domain)


@pytest.fixture
def ros_context(ros_domain: int) -> Iterator[object]:
    """A private, initialised rclpy context on ``ros_domain``; shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        if context.ok():
            rclpy.shutdown(context=context)


@pytest.fixture
def ros_node(ros_domain: int, request: pytest.FixtureRequest) -> Iterator[object]:
    """A TestNode (private context, background spin, callback errors re-raised)."""
    name = "test_" + "".join(c if c.isalnum() else "_" for c in request.node.name)[:40]
    node = _testing().TestNode(ros_domain, name)
    try:
        yield node
    finally:
        node.close()
    node.check()


@pytest.fixture
def process_group(ros_env: dict[str, str], tmp_path: Path) -> Iterator[object]:
    """Processes of one test; stopped and checked for exit status and tracebacks afterwards."""
    group = _testing().ProcessGroup(tmp_path / "logs", ros_env)
    try:
        yield group
    finally:
        group.stop()
    group.assert_healthy()


@pytest.fixture(autouse=True)
def _no_global_ros_env_mutation() -> Iterator[None]:
    """A test must not change the ROS environment of the test process (use ros_env)."""
    before = {k: os.environ.get(k) for k in _WATCHED_ENV}
    yield
    after = {k: os.environ.get(k) for k in _WATCHED_ENV}
    if after != before:
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        pytest.fail(f"the test changed os.environ {before} -> {after}; pass ros_env to child "
                    "processes and domain_id= to rclpy.init instead", pytrace=False)
