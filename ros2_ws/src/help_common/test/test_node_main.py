"""spin_node's exit paths, each in a real child process (a crash must not take the test run)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap


def _run_node_main(body: str) -> subprocess.CompletedProcess:
    script = textwrap.dedent("""
        import ctypes
        from help_common.node_main import spin_node

    """) + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)


def test_a_native_crash_prints_where_the_node_died():
    done = _run_node_main("""
        def make_crashing_node():
            ctypes.string_at(0)          # a segfault in native code

        spin_node(make_crashing_node)
    """)
    assert done.returncode == -signal.SIGSEGV, done
    assert "Fatal Python error" in done.stderr and "make_crashing_node" in done.stderr, \
        done.stderr


def test_a_startup_error_is_one_line_and_status_2():
    done = _run_node_main("""
        def make_misconfigured_node():
            raise SystemExit("parameter 'horizon' must be > 0")

        spin_node(make_misconfigured_node)
    """)
    assert done.returncode == 2, done
    assert "parameter 'horizon' must be > 0" in done.stdout
    assert "Traceback" not in done.stdout + done.stderr
