"""PoseHistory: a camera frame is placed only with the pose of its own step."""

import threading

import pytest

from warehouse_sim.pose_history import Pose, PoseHistory

STEP = 500_000_000                       # a step's stamp in ns (step_period 0.5 s)


def pose(y: int) -> Pose:
    return Pose((7, y), (0, 1), [(7, y + 1)])


def test_a_frame_of_a_skipped_step_gets_no_pose_not_the_newest():
    """A burst of steps left only the newest world state: the frame of step 3 must not be
    placed at step 4's cell (it would report the pallet a cell too far)."""
    history = PoseHistory()
    history.add(0, pose(0))
    history.add(4 * STEP, pose(2))                        # steps 1-3 were skipped
    assert history.at(3 * STEP, timeout=0.0) is None
    assert history.at(4 * STEP, timeout=0.0).cell == (7, 2)
    assert history.at(0, timeout=0.0).cell == (7, 0)


def test_a_pose_arriving_while_the_frame_waits_is_used():
    history = PoseHistory()
    arrived = threading.Event()

    def late() -> None:
        arrived.wait(5)
        history.add(STEP, pose(1))

    threading.Thread(target=late, daemon=True).start()
    got = []
    waiter = threading.Thread(target=lambda: got.append(history.at(STEP, timeout=10.0)))
    waiter.start()
    arrived.set()
    waiter.join(10)
    assert got and got[0] is not None and got[0].cell == (7, 1)


def test_the_history_is_bounded_and_close_wakes_waiters():
    history = PoseHistory(size=3)
    for step in range(10):
        history.add(step * STEP, pose(step))
    assert len(history) == 3
    assert history.at(6 * STEP, timeout=0.0) is None      # evicted
    assert history.at(9 * STEP, timeout=0.0).cell == (7, 9)
    got = []
    waiter = threading.Thread(target=lambda: got.append(history.at(42, timeout=30.0)))
    waiter.start()
    history.close()
    waiter.join(5)
    assert not waiter.is_alive() and got == [None]
    with pytest.raises(ValueError):
        PoseHistory(size=0)
