"""Complete graph listings on a loaded machine (issue #26): `node list`, `node list -c`,
`service list -t`, `topic list` and `node info` against nine stand-in nodes in three
processes (graph_helper.py, default discovery settings), while one busy-loop process per
CPU core runs. Each round runs the listings at the same time, as a console user and a
script might; every round must list every node and endpoint.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
GRAPH_HELPER = HERE / 'graph_helper.py'
PROCESSES = ('gA', 'gB', 'gC')
NODES_PER_PROCESS = 3
ROUNDS = 3


def _load_graph_helper():
    spec = importlib.util.spec_from_file_location('ros2_lite_graph_helper', GRAPH_HELPER)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


graph_helper = _load_graph_helper()
NAMESPACES = [f'/{p}_{i}' for p in PROCESSES for i in range(NODES_PER_PROCESS)]
NODES = sorted(f'{ns}/agent' for ns in NAMESPACES)


@pytest.fixture(scope='module')
def cpu_load() -> Iterator[list[subprocess.Popen]]:
    """One busy loop per core for the whole module, killed at the end."""
    procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
             for _ in range(os.cpu_count() or 2)]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait(10)


@pytest.fixture(scope='module')
def stand_ins(start, cpu_load) -> None:
    """Three processes of three agent-like nodes each, started under the CPU load."""
    for prefix in PROCESSES:
        start('--prefix', prefix, '--count', str(NODES_PER_PROCESS), script=GRAPH_HELPER,
              ready_timeout=60.0)


def parse_node_info(text: str) -> dict[str, list[tuple[str, str]]]:
    """`ros2 node info` text -> section title -> (name, type) entries."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for line in text.splitlines():
        if line.startswith('    ') and current is not None and line.strip():
            name, _, types = line.strip().partition(': ')
            sections[current].append((name, types))
        elif line.startswith('  ') and line.rstrip().endswith(':'):
            current = line.strip()[:-1]
            sections[current] = []
    return sections


def test_listings_are_complete_under_cpu_load(ros_env, stand_ins, cpu_load) -> None:
    assert all(p.poll() is None for p in cpu_load)
    probe = NODES[4]
    probe_ns = probe.rsplit('/', 1)[0]
    commands = {
        'nodes': ('node', 'list'),
        'count': ('node', 'list', '-c'),
        'services': ('service', 'list', '-t'),
        'topics': ('topic', 'list'),
        'info': ('node', 'info', probe),
    }
    want_services = {f'{name} [{types}]'
                     for ns in NAMESPACES
                     for name, types in graph_helper.expected_endpoints(ns)['Service Servers']}
    want_topics = {name for ns in NAMESPACES for section in ('Subscribers', 'Publishers')
                   for name, _ in graph_helper.expected_endpoints(ns)[section]}
    for round_no in range(ROUNDS):
        started = time.monotonic()
        procs = {key: subprocess.Popen(
            [sys.executable, '-m', 'ros2_lite', *args], env=ros_env,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for key, args in commands.items()}
        out = {}
        for key, proc in procs.items():
            stdout, stderr = proc.communicate(timeout=30)
            assert proc.returncode == 0, f'{commands[key]}: {stderr}'
            out[key] = stdout
        took = time.monotonic() - started
        where = f'round {round_no} ({took:.1f} s)'
        assert out['nodes'].splitlines() == NODES, where
        assert out['count'] == f'{len(NODES)}\n', where
        assert want_services <= set(out['services'].splitlines()), where
        assert want_topics <= set(out['topics'].splitlines()), where
        info = parse_node_info(out['info'])
        assert out['info'].splitlines()[0] == probe, where
        for section, entries in graph_helper.expected_endpoints(probe_ns).items():
            assert set(entries) <= set(info.get(section, [])), (where, section, out['info'])


def test_spin_time_is_a_minimum_for_node_info(ros2, stand_ins) -> None:
    started = time.monotonic()
    result = ros2('node', 'info', NODES[0], '--spin-time', '3')
    assert result.returncode == 0, result.stderr
    assert time.monotonic() - started >= 3.0
    missing = ros2('node', 'info', '/no_such/node')
    assert missing.returncode == 1
    assert "Unable to find node '/no_such/node'" in missing.stderr
