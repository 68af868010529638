"""Optional dependencies: a skip on a developer's machine, a failure in CI.

Why: a test that skips because ``llama_cpp`` or the GGUF model is missing looks like a pass in
a CI summary. ``scripts/setup.sh`` installs these dependencies, so under
``WAREHOUSE_HELP_STRICT=1`` (set by ``.ci/run``) their absence is a broken install and fails.
Things the project does *not* install (e.g. ``launch`` on the PyPI wheels) should use a plain
``pytest.skip`` with the reason instead.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType

import pytest

STRICT_ENV = "WAREHOUSE_HELP_STRICT"


def is_strict() -> bool:
    """True when missing optional dependencies must fail (``WAREHOUSE_HELP_STRICT=1``)."""
    return os.environ.get(STRICT_ENV, "") not in ("", "0", "false", "no")


def unavailable(reason: str) -> None:
    """Skip with ``reason``, or fail under strict mode (never returns)."""
    if is_strict():
        pytest.fail(f"{reason} [{STRICT_ENV}=1: the project installs this, so it must be "
                    "available]", pytrace=False)
    pytest.skip(reason)


def optional_dependency(name: str, why: str = "") -> ModuleType:
    """Import module ``name``; skip (or, strict, fail) with the import error if it is missing."""
    try:
        return importlib.import_module(name)
    except ImportError as err:
        unavailable(f"optional dependency {name!r} is not importable ({err})"
                    + (f": {why}" if why else ""))
        raise AssertionError("unreachable") from err


def optional_file(path: str | Path, what: str) -> Path:
    """``path`` if it is a file; otherwise skip (or, strict, fail) naming ``what``."""
    path = Path(path)
    if not path.is_file():
        unavailable(f"{what} not found at {path}")
    return path
