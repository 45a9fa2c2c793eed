"""The classifier's planning order and time shares (online/deadlines.py), without ROS."""

import pytest

from activeclass_ros.online.deadlines import PlanQueue


def test_earliest_deadline_first_each_in_its_share_of_the_time_left():
    queue = PlanQueue()
    queue.push("late", "r-late", 10.0)
    queue.push("soon", "r-soon", 4.0)
    queue.push("mid", "r-mid", 7.0)
    # at t = 1: 3 s left to "soon"'s deadline, shared with the two targets behind it
    assert queue.next(1.0) == ("soon", "r-soon", pytest.approx(1.0 + 3.0 / 3))
    assert queue.next(2.0) == ("mid", "r-mid", pytest.approx(2.0 + 5.0 / 2))
    assert queue.next(4.5) == ("late", "r-late", pytest.approx(10.0))  # alone: all the time left
    assert len(queue) == 0


def test_a_passed_deadline_gets_no_time_and_no_deadline_comes_last_in_arrival_order():
    queue = PlanQueue()
    queue.push("free-1", 1, None)
    queue.push("free-2", 2, None)
    queue.push("missed", 3, 5.0)
    assert queue.next(6.0) == ("missed", 3, 6.0)  # late already: plan until now (the planner's minimum)
    assert queue.next(6.0) == ("free-1", 1, None)
    assert queue.next(6.0) == ("free-2", 2, None)


def test_equal_deadlines_go_in_arrival_order_and_a_requeued_target_goes_behind():
    queue = PlanQueue()
    for target in ("a", "b", "c"):
        queue.push(target, target, 5.0)
    assert queue.pop("a") == "a"  # a newer report of "a": the older one comes out to be answered
    queue.push("a", "a2", 5.0)
    assert [queue.next(0.0)[1] for _ in range(3)] == ["b", "c", "a2"]


def test_a_target_is_queued_once_and_an_empty_queue_says_so():
    queue = PlanQueue()
    queue.push("a", 1, 1.0)
    with pytest.raises(ValueError, match="already waiting"):
        queue.push("a", 2, 1.0)
    assert "a" in queue and queue.pop("missing") is None
    queue.next(0.0)
    with pytest.raises(IndexError, match="no target"):
        queue.next(0.0)
