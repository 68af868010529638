"""Fixtures: a private ROS domain per test module, `ros2` runs, background processes.

Every CLI call is a real subprocess (`python -m ros2_lite`, the same main() as the `ros2`
console script) talking over DDS to the stand-in nodes of fleet_helper.py.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
HELPER = HERE / 'fleet_helper.py'
FAST_ANNOUNCE = HERE / 'fastdds_fast_announce.xml'


def _load_helper() -> Any:
    spec = importlib.util.spec_from_file_location('ros2_lite_fleet_helper', HELPER)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


fleet = _load_helper()


@pytest.fixture(scope='module')
def ros_env(ros_domain: int) -> dict[str, str]:
    """Environment on a leased ROS domain (the repository's ``ros_domain`` fixture)."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('ROS2_LITE_DEBUG', None)
    return env


class Background:
    """A subprocess whose stdout lines are collected by a thread (stderr kept as well)."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.args = args
        self.proc = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.errors: list[str] = []
        self._cond = threading.Condition()
        self._threads = [
            threading.Thread(target=self._pump, args=(self.proc.stdout, self.lines), daemon=True),
            threading.Thread(target=self._pump, args=(self.proc.stderr, self.errors), daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _pump(self, stream: Any, sink: list[str]) -> None:
        for line in stream:
            with self._cond:
                sink.append(line.rstrip('\n'))
                self._cond.notify_all()

    def records(self) -> list[dict]:
        """stdout lines that are JSON objects (fleet_helper's reports)."""
        out = []
        with self._cond:
            lines = list(self.lines)
        for line in lines:
            if line.startswith('{'):
                out.append(json.loads(line))
        return out

    def wait_for(self, predicate: Callable[[list[str]], bool], timeout: float) -> bool:
        """Wait until predicate(stdout lines) holds; False on timeout or process exit."""
        end = time.monotonic() + timeout
        with self._cond:
            while not predicate(self.lines):
                left = end - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not predicate(self.lines)):
                    return predicate(self.lines)
                self._cond.wait(min(left, 0.2))
            return True

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Send sig and wait; kill on timeout. Returns the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for thread in self._threads:
            thread.join(2)
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        return '\n'.join(self.lines) + '\n'

    @property
    def stderr(self) -> str:
        return '\n'.join(self.errors) + '\n'


@pytest.fixture(scope='module')
def start(ros_env: dict[str, str]) -> Iterator[Callable[..., Background]]:
    """Factory for background processes of this module; all are stopped at the end."""
    started: list[Background] = []

    def _start(*args: str, helper: bool = False, env: dict[str, str] | None = None,
               ready_timeout: float = 20.0, script: Path | None = None) -> Background:
        """helper: fleet_helper.py (fast announcements); script: another stand-in script
        that prints a "ready" line (default discovery settings); else `ros2 ARGS`."""
        run_env = dict(env or ros_env)
        if script is not None:
            cmd = [sys.executable, str(script), *args]
            helper = True
        elif helper:
            run_env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(FAST_ANNOUNCE)
            cmd = [sys.executable, str(HELPER), *args]
        else:
            cmd = [sys.executable, '-m', 'ros2_lite', *args]
        proc = Background(cmd, run_env)
        started.append(proc)
        if helper:
            ready = proc.wait_for(lambda lines: any('"ready"' in x for x in lines), ready_timeout)
            assert ready, f'helper did not start: {proc.stderr}'
        return proc

    yield _start
    for proc in reversed(started):
        proc.stop()


@pytest.fixture(scope='module')
def ros2(ros_env: dict[str, str]) -> Callable[..., subprocess.CompletedProcess]:
    """Run `ros2 ARGS...` to completion in this module's domain."""

    def _run(*args: str, timeout: float = 30.0, stdin: str | None = None,
             env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, '-m', 'ros2_lite', *args], env=env or ros_env, input=stdin,
            capture_output=True, text=True, timeout=timeout,
        )

    return _run


def yaml_documents(text: str) -> list[Any]:
    """Split `ros2 topic echo` output at '---' lines into parsed YAML documents."""
    import yaml

    docs = []
    for chunk in text.split('\n---\n'):
        if chunk.strip() and chunk.strip() != '---':
            docs.append(yaml.safe_load(chunk))
    return docs


@pytest.fixture
def parse_echo() -> Callable[[str], list[Any]]:
    """The yaml_documents helper as a fixture (test modules are imported by path)."""
    return yaml_documents


@pytest.fixture(scope='session')
def declared_params() -> dict[str, Any]:
    """fleet_helper.PARAMS: what `fleet_helper.py --params` declares."""
    return dict(fleet.PARAMS)


@pytest.fixture(scope='session')
def expected_request() -> Callable[[int], dict]:
    """fleet_helper.expected_request: fields of the i-th published HelpRequest."""
    return fleet.expected_request
