"""The wire-contract constants equal the help_msgs constants (a change on either side fails)."""

from __future__ import annotations

import pytest

msg = pytest.importorskip("help_msgs.msg")

from help_common.constants import AckResult, Decision, PlanStatus, RobotStatus  # noqa: E402


def _msg_constants(cls, prefix: str = "") -> dict[str, int]:
    return {name[len(prefix):]: getattr(cls, name) for name in dir(cls)
            if name.isupper() and name.startswith(prefix) and isinstance(getattr(cls, name), int)}


@pytest.mark.parametrize(("enum", "msg_cls", "prefix"), [
    (Decision, msg.HelpConfirmation, ""),
    (AckResult, msg.HelpAck, ""),
    (PlanStatus, msg.HelpOffer, "PLAN_"),
])
def test_enums_pinned_to_message_constants(enum, msg_cls, prefix):
    assert {e.name: int(e) for e in enum} == _msg_constants(msg_cls, prefix)


def test_status_vocabulary_is_the_documented_one():
    from pathlib import Path

    doc = (Path(msg.__file__).resolve().parents[3] / "share" / "help_msgs" / "msg"
           / "RobotState.msg")
    text = doc.read_text() if doc.is_file() else ""
    line = next((ln for ln in text.splitlines() if ln.startswith("string status")), "")
    for status in RobotStatus:
        if line:
            assert f'"{status.value}"' in line, (status, line)
