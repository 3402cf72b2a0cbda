"""The lock-step bookkeeping and start gate, pure (no DDS, no clock: times are given)."""
import numpy as np

from formation_ros.core.law import LawParams
from formation_ros.core.lockstep import StartGate, StepBook


def test_a_step_completes_when_every_awaited_robot_answers_once():
    book = StepBook(3, step_timeout=5.0)
    book.begin(0.0)
    assert book.waiting() == [0, 1, 2] and not book.complete
    assert book.answer(1) == (True, False)
    assert book.answer(1) == (False, False)  # a second command the same step counts once
    book.answer(0)
    assert not book.complete and book.waiting() == [2]
    book.answer(2)
    assert book.complete and book.waiting() == []


def test_a_silent_robot_becomes_absent_then_is_awaited_again_once_it_answers():
    book = StepBook(2, step_timeout=0.5, resend_after=0.2)
    book.begin(10.0)
    book.answer(0)
    assert book.to_resend(10.1) == [] and book.to_resend(10.25) == [1]
    assert book.to_resend(10.3) == []  # not again before another resend_after
    assert book.overdue(10.4) == []  # within step_timeout
    assert book.overdue(10.6) == [1] and book.absent == {1} and book.complete
    book.begin(11.0)  # the next step does not wait for the absent robot
    assert book.waiting() == [0] and book.pending == 1
    assert book.answer(1) == (True, True)  # it answers: back, awaited from the next step
    assert book.absent == set() and not book.complete
    book.answer(0)
    assert book.complete
    book.begin(12.0)
    assert book.waiting() == [0, 1]


def test_start_gate_waits_for_the_missing_until_its_timeout_then_says_why():
    gate = StartGate(created=0.0, timeout=5.0)
    assert gate.check(1.0, ["robot_1"], holding=False) == (False, [])
    assert gate.check(2.0, [], holding=True) == (False, [])
    ok, warnings = gate.check(6.0, ["robot_1"], holding=True)
    assert ok and gate.started_at == 6.0
    assert warnings == ["starting without agents for robot_1 (not matched in 5 s)",
                        "starting without the recorder (not ready in 5 s)"]
    assert gate.check(7.0, ["robot_2"], holding=True) == (True, [])  # started once, for good
    gate = StartGate(created=0.0, timeout=5.0)
    assert gate.check(0.1, [], holding=False) == (True, []) and gate.started_at == 0.1


def test_law_params_compare_by_value():
    a = LawParams(target=[0.0, 1.0], circle_radius=0.5, obstacle_centers=[[2.0, 0.0]], obstacle_radii=[0.3])
    b = LawParams(target=np.array([0.0, 1.0]), circle_radius=0.5, obstacle_centers=[[2.0, 0.0]],
                  obstacle_radii=[0.3])
    assert a == b and not (a != b)
    c = LawParams(target=[0.0, 1.0], circle_radius=0.6, obstacle_centers=[[2.0, 0.0]], obstacle_radii=[0.3])
    assert a != c and a.same_geometry(c)
    d = LawParams(target=[0.0, 1.5], circle_radius=0.5, obstacle_centers=[[2.0, 0.0]], obstacle_radii=[0.3])
    assert not a.same_geometry(d)


def test_neighbour_book_lockstep_waits_for_the_step_then_drops_the_silent_and_takes_them_back():
    from formation_ros.core.lockstep import NeighbourBook

    book = NeighbourBook(["b", "c"], timeout=1.0)
    assert book.missing(0) == ["b", "c"]
    book.put("b", 0, (1.0, 2.0, 0.0), now=0.0)
    assert book.missing(0) == ["c"]
    assert book.overdue(0, waiting_since=0.0, now=0.9) == []  # within the timeout: wait
    assert book.overdue(0, waiting_since=0.0, now=1.1) == ["c"] and set(book.dropped) == {"c"}
    assert book.missing(0) == [] and book.used() == ["b"]  # computed without c
    book.put("b", 20, (1.1, 2.0, 0.0), now=1.2)
    assert book.missing(20) == []  # c is not waited for again ...
    assert book.rejoined() == []
    book.put("c", 20, (5.0, 5.0, 0.0), now=1.3)  # ... until it comes back
    assert book.rejoined() == ["c"] and book.rejoined() == []
    assert book.used() == ["b", "c"] and book.missing(40) == ["b", "c"]
    book.put("b", 10, (0.0, 0.0, 0.0), now=1.4)
    assert book.value("b") == (1.1, 2.0, 0.0)  # an older stamp is ignored
    book.add(["d", "b"])
    assert book.names == ["b", "c", "d"] and book.value("d") is None


def test_neighbour_book_realtime_drops_a_source_whose_poses_stop():
    from formation_ros.core.lockstep import NeighbourBook

    book = NeighbourBook(["b", "c"], timeout=0.5)
    book.start_clock(10.0)
    book.put("b", 1, "pose", now=10.3)
    assert book.stale(10.4) == []
    assert book.stale(10.6) == ["c"]  # never sent anything
    book.put("b", 2, "pose", now=10.6)
    assert book.stale(11.0) == [] and book.stale(11.2) == ["b"]
    assert book.stale(12.0) == []  # named once
    assert book.used() == []
    book.put("b", 3, "pose", now=12.0)
    assert book.rejoined() == ["b"] and book.used() == ["b"]
    shared = {}  # several agents of one process read the same latest samples
    one, two = NeighbourBook(["b"], 0.5, shared), NeighbourBook(["b", "c"], 0.5, shared)
    one.put("b", 5, "pose", now=0.0)
    assert two.value("b") == "pose" and set(shared) == {"b", "c"}


def test_a_step_waits_for_an_alive_agent_past_step_timeout_naming_it_then_gives_up():
    """An agent whose cmd_vel publisher is alive is waited for (named every step_timeout)
    up to alive_wait step_timeouts; one that is not alive is given up on after one."""
    book = StepBook(3, step_timeout=1.0, resend_after=10.0, alive_wait=4)
    book.begin(0.0)
    book.answer(0)
    assert book.overdue(0.9, alive=lambda: {1}) == [] and book.to_report(0.9) == []
    assert book.overdue(1.1, alive=lambda: {1}) == [2]  # 2 is not alive: absent
    assert not book.complete and book.waiting() == [1]
    assert book.to_report(1.1) == [1] and book.to_report(1.5) == []  # named once a step_timeout
    assert book.to_report(2.2) == [1]
    assert book.overdue(3.9, alive=lambda: {1}) == []  # still within 4 step_timeouts
    assert book.overdue(4.1, alive=lambda: {1}) == [1] and book.complete and book.absent == {1, 2}


def test_steps_taken_without_a_command_are_noted_per_robot_as_ranges():
    from formation_ros.core.lockstep import describe_missed, missed_of_rows, missed_rows

    book = StepBook(3, step_timeout=0.5)
    for step in range(8):
        book.begin(float(step))
        book.answer(0)
        if step not in (2, 3, 4, 6):
            book.answer(1)
        if step != 7:
            book.answer(2)
        book.close(step)
    assert book.missed == [[], [[2, 4], [6, 6]], [[7, 7]]]
    names = ["robot_0", "robot_1", "robot_2"]
    assert describe_missed(names, book.missed) == "robot_1 steps 2-4, 6 (4), robot_2 step 7 (1)"
    assert describe_missed(names, [[], [], []]) == ""
    rows = missed_rows(book.missed)
    assert rows == [[1, 2, 4], [1, 6, 6], [2, 7, 7]]
    assert missed_of_rows(np.array(rows), 3) == book.missed
    assert missed_of_rows(np.zeros((0, 3), dtype=int), 2) == [[], []]


def test_a_stall_is_every_driven_robot_stopped_at_once_and_counted_once():
    from formation_ros.core.lockstep import StallWatch

    watch = StallWatch()
    driven = [True, True, False]  # the third robot's agent never commanded it
    assert not watch.update(1.0, [True, False, True], driven)  # one robot late: a timeout, not a stall
    assert watch.update(2.0, [True, True, True], driven)  # both driven ones at once
    assert not watch.update(2.1, [True, True, True], driven)  # the same stall
    assert not watch.update(3.0, [False, True, True], driven)
    assert watch.update(4.0, [True, True, True], driven)
    assert watch.stalls == [2.0, 4.0]
    lone = StallWatch()
    assert not lone.update(1.0, [True], [True]) and lone.stalls == []  # one robot: its timeouts only
