"""ROS domain ids for tests: unique across every test process on the machine.

Why: DDS maps a domain id to UDP ports; ids above 101 reach into Linux's ephemeral port range
(the ROS docs' safe range is 0-101), and two test processes that pick the same id see each
other's nodes. Each lease holds an ``flock`` on ``<dir>/<id>.lock``; the kernel drops the lock
when the holder exits, even on SIGKILL, so a crashed test run never leaks an id. Id 0 (the
default a developer's own shell uses) is never handed out, and neither are the ids the
project reserves for fleet files, replays and trial runs (``help_common.domains``): a test
never joins a fleet someone is running on the same machine.
"""

from __future__ import annotations

import fcntl
import os
import socket
import tempfile
from pathlib import Path

from help_common import domains as project_domains

#: The ids handed out (inclusive): the project's test block, below the ephemeral port range.
FIRST_ID = project_domains.TESTS.start
LAST_ID = project_domains.TESTS.stop - 1


def lock_dir() -> Path:
    """Where the lock files live (``WAREHOUSE_TESTING_DOMAIN_DIR`` overrides)."""
    override = os.environ.get("WAREHOUSE_TESTING_DOMAIN_DIR")
    return Path(override) if override else Path(tempfile.gettempdir()) / "warehouse_testing_domains"


class DomainLease:
    """One domain id held by this process until :meth:`release` (or process exit)."""

    def __init__(self, domain_id: int, fd: int, path: Path) -> None:
        self.domain_id = domain_id
        self._fd: int | None = fd
        self.path = path

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Give the id back; idempotent."""
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.release()

    def __int__(self) -> int:
        return self.domain_id

    def __repr__(self) -> str:
        return f"DomainLease({self.domain_id}, held={self.held})"


def domain_in_use(domain_id: int, participants: int = 4) -> bool:
    """Whether a DDS participant already runs on ``domain_id`` on this machine.

    Why: a process that picked its domain without a lease (a fleet, a trial run, an older test)
    holds no lock file. RTPS gives the i-th participant of domain d the metatraffic unicast port
    7400 + 250 d + 10 + 2 i, bound without address reuse, so a port that cannot be bound means
    that domain is taken.
    """
    for index in range(participants):
        port = 7400 + 250 * int(domain_id) + 10 + 2 * index
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("0.0.0.0", port))
            except OSError:
                return True
    return False


def allocate(directory: Path | None = None) -> DomainLease:
    """Lease a free domain id in [FIRST_ID, LAST_ID]; RuntimeError if all are taken.

    An id is free when no other lease holds its lock file and no DDS participant is running on
    it (see :func:`domain_in_use`). The search starts at an offset derived from the pid so that
    concurrent test processes rarely contend for the same lock file.
    """
    directory = directory or lock_dir()
    directory.mkdir(parents=True, exist_ok=True)
    try:
        directory.chmod(0o1777)          # shared by every user's test runs
    except OSError:
        pass
    count = LAST_ID - FIRST_ID + 1
    offset = os.getpid() % count
    for i in range(count):
        domain_id = FIRST_ID + (offset + i) % count
        path = directory / f"{domain_id}.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        if domain_in_use(domain_id):
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return DomainLease(domain_id, fd, path)
    raise RuntimeError(f"all ROS domain ids {FIRST_ID}..{LAST_ID} are leased or in use (locks "
                       f"in {directory}); too many concurrent test processes or fleets")


def ros_env(domain_id: int, base: dict[str, str] | None = None, **extra: str) -> dict[str, str]:
    """A child-process environment on ``domain_id`` (copy of ``base`` or os.environ).

    Discovery stays on localhost and output unbuffered, so that a log read at teardown holds
    everything the process printed.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env
