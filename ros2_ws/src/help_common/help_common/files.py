"""Atomic file writes (plain Python): the one implementation every package uses.

Why: results, trial records, the simulator's saved world and private keys must never be seen
half-written, not even by a process killed in the middle. The data goes to a temporary file in
the target's folder (same file system), with its final mode from the first byte on, is fsynced
and renamed over the target; on any failure the temporary file is removed.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: str | os.PathLike[str], data: bytes | str, *, mode: int = 0o644,
                 make_parents: bool = True) -> None:
    """Replace ``path`` by ``data`` (str is written as UTF-8) in one rename."""
    target = Path(path)
    if make_parents:
        target.parent.mkdir(parents=True, exist_ok=True)
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as out:
            out.write(payload)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
