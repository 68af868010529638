"""The project's ROS_DOMAIN_ID ranges, disjoint so that a fleet, a replay, an experiment and the
tests on one machine never share a DDS domain.

RTPS ports are 7400 + 250 * domain + offsets; domains 0-101 keep every participant's ports
below Linux's ephemeral port range (32768-60999), where a higher domain's ports can be taken by
any outgoing connection. Within that range:

=========  ===========================================================================
0          ROS's default: left to other ROS graphs, none of this project's tools use it
1-9        fleet files (``domain:``; ``launch_fleet.sh`` default 7)
10-19      ``replay_trial.sh`` (default 12), so a replayed bag never reaches a live fleet
20-49      ``run_trials.sh`` / the Experiment-2 trial runner (20 + pid % 30)
50-101     tests (50 + pid % 52)
=========  ===========================================================================
"""

from __future__ import annotations

import os

FLEETS = range(1, 10)
REPLAY = range(10, 20)
TRIALS = range(20, 50)
TESTS = range(50, 102)
FLEET_DEFAULT = 7
REPLAY_DEFAULT = 12
SAFE_MAX = 101


def pick(block: range, seed: int | None = None) -> int:
    """A domain of ``block`` derived from ``seed`` (default: this process's pid)."""
    value = os.getpid() if seed is None else int(seed)
    return block.start + value % len(block)


def check_domain(value: object) -> int:
    """A ROS_DOMAIN_ID in the safe range 0-101; ValueError otherwise."""
    try:
        domain = int(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"a ROS domain id is an integer, got {value!r}") from None
    if not 0 <= domain <= SAFE_MAX:
        raise ValueError(f"ROS domain id {domain} is outside 0-{SAFE_MAX} (higher domains' "
                         f"DDS ports overlap the Linux ephemeral port range)")
    return domain
